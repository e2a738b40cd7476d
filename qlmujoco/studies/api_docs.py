"""Build the browsable API reference of every module of qlmujoco (HTML, with pdoc).

    qlmujoco api_docs [--out build/api]        (python -m experiments.api_docs in a checkout)

then open ``build/api/index.html``. The pages come from the docstrings (Google style: ``Args:``,
``Returns:``, ``Raises:``), one per module, with a search box; ``build/`` is ignored by git. Needs
pdoc (``pip install -e ".[docs]"`` in a checkout; the ``[test]`` extra has it too, and a test builds the
reference so that a docstring pdoc cannot render fails there).

The folder is built under a temporary name beside ``--out`` and renamed into place when complete,
replacing a previous reference there; a folder that holds anything else is refused.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import shutil
import sys
import tempfile
import time
from pathlib import Path

import qlmujoco
from . import commands
from qlmujoco.cli import OutputError, check_output_dir

DEFAULT_OUT = Path("build") / "api"
INDEX = "qlmujoco.html"
"""The package's own page: a folder holding it is an API reference this command may replace."""


def module_names() -> list[str]:
    """The modules to hand pdoc: the package, and every module or subpackage whose parent package
    defines ``__all__`` (pdoc walks the other subpackages' modules itself, and stops at an
    ``__all__`` that does not list them); never ``qlmujoco.__main__``, which runs the command
    line when imported."""
    names = ["qlmujoco"]
    for info in pkgutil.walk_packages(qlmujoco.__path__, "qlmujoco."):  # imports the subpackages
        parent = importlib.import_module(info.name.rpartition(".")[0])
        if info.name != "qlmujoco.__main__" and hasattr(parent, "__all__"):
            names.append(info.name)
    return names


def build(out: Path, show_source: bool = True) -> list[Path]:
    """Render the reference of `module_names` into the folder ``out`` (created or replaced, see
    the module docstring); returns the HTML pages written. ``show_source``: include each
    function's highlighted source (about two thirds of the build time)."""
    try:
        import pdoc
        import pdoc.render
    except ImportError:
        raise OutputError('the API reference needs pdoc: pip install pdoc (in a checkout: pip install -e ".[docs]")') from None
    out = Path(out)
    if out.exists() and any(out.iterdir()) and not (out / INDEX).exists():
        raise OutputError(f"--out {out}: holds other files, not an API reference; give a new or empty folder")
    check_output_dir(out.parent, f"--out {out}: folder")
    pdoc.render.configure(docformat="google", footer_text=f"qlmujoco {qlmujoco.__version__}", search=True,
                          show_source=show_source)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        pdoc.pdoc(*module_names(), output_directory=tmp)
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return sorted(out.rglob("*.html"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog=commands.prog("api_docs"), description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output folder (default {DEFAULT_OUT})")
    args = ap.parse_args(argv)
    start = time.perf_counter()
    try:
        pages = build(args.out)
    except OutputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote the API reference, {len(pages)} pages, to {args.out / 'index.html'} "
          f"(total time {time.perf_counter() - start:.1f} s)")
    return 0
