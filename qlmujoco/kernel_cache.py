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

One cache for every copy of the same source. Inside its cache folder numba files each module's
kernels under a subfolder named by a hash of the module's absolute folder, so a second clone, a
non-editable install or a moved checkout of the very same source would compile everything again.
`PackageCacheLocator` names the subfolder by the module's place in the package instead
(``qlmujoco``, ``qlmujoco.fleet``) and stamps each index with a hash of the module's content, so
every copy of one source at any path shares one set of compiled kernels; numba's own checks stay
(its version, the Python version, the CPU, the function's bytecode). It plugs in through numba's
documented ``CACHE_LOCATOR_CLASSES`` setting (numba 0.62 and later; set for this process only,
ahead of numba's own locators, which still serve every other module). With an older numba the
subfolders stay per path, and `kernel_cache_is_warm` says so: it looks in the subfolder numba will
read.
"""

from __future__ import annotations

import hashlib
import os
import pickle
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

    Sets ``NUMBA_CACHE_DIR`` (inherited by worker processes), ``numba.config.CACHE_DIR`` and,
    where numba allows it, ``numba.config.CACHE_LOCATOR_CLASSES`` (`LOCATORS`; this process only:
    a worker sets it again when it imports qlmujoco); numba reads them when a ``cache=True``
    function is decorated, so call this before importing the modules that define kernels.
    """
    name = f"kernels-{source_hash(package_dir)}"
    folders = [root / name for root in _candidate_roots()]
    folder = next((f for f in folders if _writable(f)), folders[-1])
    os.environ["NUMBA_CACHE_DIR"] = str(folder)
    import numba

    # numba re-reads every setting from the NUMBA_* variables when one of them has changed since
    # it last looked (at its import, or at a compilation): let it see this one now, so that the
    # settings made below are not reset at the next compilation.
    numba.config.reload_config()
    numba.config.CACHE_DIR = str(folder)
    if _locator_class() is not None and sys.modules.get(__name__) is not None:  # numba imports it by name
        numba.config.CACHE_LOCATOR_CLASSES = LOCATORS
    return folder


LOCATORS = (f"{__name__}.PackageCacheLocator,UserProvidedCacheLocator,InTreeCacheLocator,"
            "UserWideCacheLocator,IPythonCacheLocator,ZipCacheLocator")
"""numba's ``CACHE_LOCATOR_CLASSES`` while qlmujoco is imported: `PackageCacheLocator` for the
package's own modules, then numba's default locators in numba's order for everything else."""


def package_subfolder(py_file: str | os.PathLike) -> str | None:
    """The cache subfolder of a module of this package, named by its folder inside the package
    (``qlmujoco`` for ``qlmujoco/grid.py``, ``qlmujoco.fleet`` for ``qlmujoco/fleet/kernels.py``);
    None for a file outside the package."""
    try:
        rel = Path(py_file).resolve().relative_to(PACKAGE_DIR)
    except ValueError:
        return None
    return ".".join((PACKAGE_DIR.name,) + rel.parts[:-1])


try:  # numba 0.62 and later: pluggable locators, numba's own ones public
    from numba.core.caching import UserProvidedCacheLocator as _NumbaLocator
    from numba.core.config import CACHE_LOCATOR_CLASSES as _  # noqa: F401
except ImportError:
    _NumbaLocator = None

if _NumbaLocator is not None:
    class PackageCacheLocator(_NumbaLocator):
        """numba's locator for ``NUMBA_CACHE_DIR``, for this package's modules only, with the
        subfolder named by the module's place in the package (`package_subfolder`) instead of a
        hash of its absolute folder, and the index stamped with the SHA-256 of the module's bytes
        (not its path or modification time)."""

        @classmethod
        def from_function(cls, py_func, py_file):
            if package_subfolder(py_file) is None:
                return None  # not ours: the next locator in LOCATORS
            return super().from_function(py_func, py_file)

        @classmethod
        def get_suitable_cache_subpath(cls, py_file):
            return package_subfolder(py_file)

        def get_source_stamp(self):
            return hashlib.sha256(Path(self._py_file).read_bytes()).hexdigest()


def _locator_class():
    """`PackageCacheLocator`, or None where numba has no pluggable locators (before 0.62)."""
    return None if _NumbaLocator is None else PackageCacheLocator


_FOLDER: Path | None = None


def kernel_cache_dir() -> Path:
    """The folder that holds this package's compiled kernels (set up on importing qlmujoco)."""
    global _FOLDER
    if _FOLDER is None:
        _FOLDER = configure_kernel_cache()
    return _FOLDER


def kernels_subfolder(py_file: str | os.PathLike = PACKAGE_DIR / "grid.py") -> Path:
    """The folder numba reads and writes the kernels of the module ``py_file`` in: under
    `kernel_cache_dir`, `package_subfolder` where `PackageCacheLocator` is in use, else numba's
    own per-path subfolder (the module's folder name and a SHA-1 of its absolute path)."""
    import numba
    import numba.core.caching as caching

    if _locator_class() is not None and numba.config.CACHE_LOCATOR_CLASSES == LOCATORS:
        return kernel_cache_dir() / package_subfolder(py_file)
    return kernel_cache_dir() / caching._CacheLocator.get_suitable_cache_subpath(str(py_file))


def kernel_cache_is_warm() -> bool:
    """True when numba will load the package's top-level kernels (the map's, the learner's, the
    planners' and the searches') from the cache instead of compiling them: their subfolder
    (`kernels_subfolder`) holds an index written by this numba version for this Python version.
    The folder is keyed by the package's source, so such an index was written for this very
    source, at any path. False means the coming first calls compile the kernels they use (a
    one-off cost)."""
    import numba

    tag = f".py{sys.version_info[0]}{sys.version_info[1]}{getattr(sys, 'abiflags', '')}.nbi"
    for index in kernels_subfolder().glob(f"*{tag}"):
        try:
            with open(index, "rb") as f:
                if pickle.load(f) == numba.__version__:  # numba's first record: its version
                    return True
        except Exception:  # unreadable, cut off, another format: numba would not use it either
            continue
    return False
