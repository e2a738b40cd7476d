"""Where numba keeps the package's compiled kernels: a folder named by a hash of the package's source.

numba's on-disk cache (``cache=True``) decides whether a saved kernel is still good by the
modification time and size of the one file that defines it. A kernel that calls a compiled
function from another module (``planners._ql_rollout`` calls ``qlearning.greedy_rollout``) keeps
its old machine code after that other module is edited. `configure_kernel_cache` points numba at a
folder named by a SHA-256 of every ``*.py`` file of the package (subpackages included, the studies
aside: `NOT_KERNEL_SOURCE`): any edit anywhere in that code gives a new, empty folder, so every kernel is compiled afresh once and a
stale kernel cannot be loaded. ``qlmujoco/__init__.py`` calls it before any module compiles.

The folder is ``$QLMUJOCO_CACHE_DIR/kernels-<hash>`` when that variable is set, else
``$XDG_CACHE_HOME/qlmujoco/kernels-<hash>`` (``~/.cache/qlmujoco/...``), else, when neither can
be written, the same under the system's temporary folder. numba's cache folder is one setting per
process, so other numba code in a process that imports qlmujoco caches there too. Old folders are
never reused; delete ``~/.cache/qlmujoco`` to reclaim their space.
"""

from __future__ import annotations

import hashlib
import os
import sys
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent

NOT_KERNEL_SOURCE = ("studies", "models")
"""Subfolders of the package left out of the hash: the studies (`qlmujoco.studies`) and the robot
and map files (``models``: in a checkout they are the top-level ``models/``, outside the package;
an installed wheel has them as ``qlmujoco/models/``, helper scripts included, and leaving them out
gives the checkout and the wheel of one source the same hash). Nothing else in the package imports them and they define no kernels (a test holds
both), so no compiled kernel can depend on their code; an edit to a study keeps the cache."""


def source_hash(package_dir: str | os.PathLike = PACKAGE_DIR) -> str:
    """First 16 hex digits of the SHA-256 over every ``*.py`` file under ``package_dir``
    (relative path and bytes, in sorted order); ``__pycache__`` and the top-level folders named in
    `NOT_KERNEL_SOURCE` are ignored."""
    root = Path(package_dir)
    h = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts
                       and p.relative_to(root).parts[0] not in NOT_KERNEL_SOURCE):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        try:
            h.update(path.read_bytes())
        except OSError:  # a dangling link: hash its name only
            h.update(b"<unreadable>")
        h.update(b"\0")
    return h.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK | os.X_OK)


def _candidate_roots() -> list[Path]:
    roots = []
    if os.environ.get("QLMUJOCO_CACHE_DIR"):
        roots.append(Path(os.environ["QLMUJOCO_CACHE_DIR"]))
    try:
        xdg = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        roots.append(Path(xdg) / "qlmujoco")
    except (RuntimeError, KeyError):  # no home folder known
        pass
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    roots.append(Path(tempfile.gettempdir()) / f"qlmujoco-{uid}")
    return roots


def configure_kernel_cache(package_dir: str | os.PathLike = PACKAGE_DIR) -> Path:
    """Point numba's disk cache at ``<root>/kernels-<source_hash(package_dir)>`` and return it.

    Sets ``NUMBA_CACHE_DIR`` (inherited by worker processes) and, if numba is already imported,
    ``numba.config.CACHE_DIR``; numba reads it when a ``cache=True`` function is decorated, so
    call this before importing the modules that define kernels.
    """
    name = f"kernels-{source_hash(package_dir)}"
    folders = [root / name for root in _candidate_roots()]
    folder = next((f for f in folders if _writable(f)), folders[-1])
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    if "numba" in sys.modules:
        sys.modules["numba"].config.CACHE_DIR = str(folder)
    return folder


_FOLDER: Path | None = None


def kernel_cache_dir() -> Path:
    """The folder that holds this package's compiled kernels (set up on importing qlmujoco)."""
    global _FOLDER
    if _FOLDER is None:
        _FOLDER = configure_kernel_cache()
    return _FOLDER


def kernel_cache_is_warm() -> bool:
    """True when the kernel folder already holds compiled kernels (numba ``*.nbi`` index files):
    False means the coming first calls compile every kernel they use (a one-off cost)."""
    return any(kernel_cache_dir().rglob("*.nbi"))
