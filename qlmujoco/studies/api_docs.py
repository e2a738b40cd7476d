"""Build the browsable API reference of every module of qlmujoco (HTML, with pdoc).

    qlmujoco api_docs [--out build/api]        (python -m experiments.api_docs in a checkout)

then open ``build/api/index.html``. The pages come from the docstrings (Google style: ``Args:``,
``Returns:``, ``Raises:``), one per module, with a search box; ``build/`` is ignored by git. Needs
pdoc (``pip install -e ".[docs]"`` in a checkout; the ``[test]`` extra has it too, and a test builds the
reference so that a docstring pdoc cannot render fails there).

The pages are rendered under a temporary name beside ``--out`` and moved into it, listed in its
``manifest.json`` as every study's folder is: a rebuild replaces the previous build's pages and
removes those it no longer writes; files that no manifest lists (your notes beside the reference)
are never deleted. ``--out`` naming a file is refused in one line.
"""

from __future__ import annotations

import importlib
import os
import pkgutil
import shutil
import sys
import tempfile
import time
from pathlib import Path

import qlmujoco
from . import commands
from qlmujoco.cli import MANIFEST, OneLineParser, OutputError, RunFiles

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


def expected_pages() -> list[str]:
    """The files a build writes, relative to ``--out``: a page per module, the index and the search
    index (known before pdoc runs, so that a clash is refused before any work)."""
    names = ["qlmujoco"] + [m.name for m in pkgutil.walk_packages(qlmujoco.__path__, "qlmujoco.")]
    return ["index.html", "search.js"] + [n.replace(".", "/") + ".html" for n in names if n != "qlmujoco.__main__"]


def _refuse_clash(out: Path, clash: list[str]) -> None:
    if clash:
        raise OutputError(f"--out {out}: {out / clash[0]} is a file that no manifest lists; the reference would "
                          "replace it; move it or choose another --out")


def build(out: Path, show_source: bool = True) -> list[Path]:
    """Render the reference of `module_names` into the folder ``out``; returns the HTML pages
    written. ``show_source``: include each function's highlighted source (about two thirds of the
    build time).

    The folder follows every study's rule (`qlmujoco.cli.RunFiles`): the pages are rendered in a
    temporary folder beside it, then moved in one by one, each listed in ``out/manifest.json``;
    the previous build's pages that this one did not write are removed when it completes; files
    that no manifest lists are left alone (a page of the same name as one of them is refused, unless
    the folder is a reference built before manifests, whose pages carry `INDEX`).

    Raises:
        OutputError: no pdoc, ``out`` is a file or not writable, another run holds it, or a page
            would replace a file that no manifest lists.
    """
    try:
        import pdoc
        import pdoc.render
    except ImportError:
        raise OutputError('the API reference needs pdoc: pip install pdoc (in a checkout: pip install -e ".[docs]")') from None
    out = Path(out)
    legacy = (out / INDEX).is_file() and not (out / MANIFEST).exists()  # built by a version without manifests
    run = RunFiles.start(out, [commands.prog("api_docs"), "--out", str(out)])
    _refuse_clash(out, [p for p in expected_pages() if p in run.strays and not legacy])  # before the build
    pdoc.render.configure(docformat="google", footer_text=f"qlmujoco {qlmujoco.__version__}", search=True,
                          show_source=show_source)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        pdoc.pdoc(*module_names(), output_directory=tmp)
        written = sorted(p.relative_to(tmp) for p in tmp.rglob("*") if p.is_file())
        _refuse_clash(out, [rel.as_posix() for rel in written if rel.as_posix() in run.strays and not legacy])
        for rel in written:
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / rel, out / rel)
            run.strays.discard(rel.as_posix())  # an old reference's page, now this build's
            run.add(out / rel)
        run.finish()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return sorted(out / f for f in run.files if f.endswith(".html"))


def main(argv=None) -> int:
    ap = OneLineParser(prog=commands.prog("api_docs"), description=__doc__.splitlines()[0])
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
