"""The compiled-kernel cache is keyed on the package's source, so an edited callee can never leave
a stale kernel in use."""

import os
import pickle
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numba

import qlmujoco
from qlmujoco import kernel_cache
from qlmujoco.kernel_cache import PACKAGE_DIR, source_hash


def copy_package(tmp_path):
    target = tmp_path / "qlmujoco"
    shutil.copytree(PACKAGE_DIR, target, ignore=shutil.ignore_patterns("__pycache__"))
    return target


def test_the_source_hash_changes_with_any_python_file_of_the_package(tmp_path):
    copy = copy_package(tmp_path)
    h0 = source_hash(copy)
    assert h0 == source_hash(PACKAGE_DIR)  # content and relative paths, not the location
    callee = copy / "search.py"  # called by kernels in planners.py
    original = callee.read_bytes()
    callee.write_bytes(original.replace(b"return out", b"return out  # edited", 1))
    assert source_hash(copy) != h0
    callee.write_bytes(original)
    assert source_hash(copy) == h0
    (copy / "__pycache__").mkdir()
    (copy / "__pycache__" / "junk.py").write_text("x = 1\n")
    assert source_hash(copy) == h0  # caches do not count
    (copy / "fleet").mkdir(exist_ok=True)
    (copy / "fleet" / "new_module.py").write_text("x = 1\n")
    assert source_hash(copy) != h0  # subpackages count


def test_the_package_kernels_are_cached_in_the_hashed_folder():
    folder = qlmujoco.kernel_cache_dir()
    assert folder.name == f"kernels-{source_hash()}"
    assert numba.config.CACHE_DIR == str(folder) == os.environ["NUMBA_CACHE_DIR"]
    from qlmujoco import planners, qlearning

    for kernel in (planners._ql_rollout, planners._greedy_tour, qlearning._run_episodes):
        assert Path(kernel._cache.cache_path).is_relative_to(folder), kernel


CALLEE = "import numba\n\n@numba.njit\ndef value():\n    return {}\n"
CALLER = "import numba\nfrom .callee import value\n\n@numba.njit(cache=True)\ndef kernel():\n    return value()\n"
RUN = textwrap.dedent(
    """
    import importlib.util, sys
    sys.path.insert(0, {root!r})
    if {hashed}:
        spec = importlib.util.spec_from_file_location("kc", {kernel_cache!r})
        kc = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(kc)
        kc.configure_kernel_cache({package!r})
    from fakepkg.caller import kernel
    print(kernel())
    """
)


def run_fake(tmp_path, hashed):
    code = RUN.format(root=str(tmp_path), hashed=hashed, kernel_cache=kernel_cache.__file__,
                      package=str(tmp_path / "fakepkg"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["QLMUJOCO_CACHE_DIR"] = str(tmp_path / "cache")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return int(proc.stdout.split()[-1])


def test_editing_a_callee_in_another_module_recompiles_the_caller(tmp_path):
    """A cached kernel whose callee lives in another module: numba's own cache keeps the old
    callee (the bug this guards against), the source-keyed folder does not."""
    for hashed in (False, True):
        package = tmp_path / "fakepkg"
        shutil.rmtree(package, ignore_errors=True)
        package.mkdir()
        (package / "__init__.py").write_text("")
        (package / "caller.py").write_text(CALLER)
        (package / "callee.py").write_text(CALLEE.format(1))
        assert run_fake(tmp_path, hashed) == 1
        (package / "callee.py").write_text(CALLEE.format(2))
        # Plain numba loads the stale kernel (1); keyed on the source, the edit is seen (2).
        assert run_fake(tmp_path, hashed) == (2 if hashed else 1)
    assert any((tmp_path / "cache").rglob("*.nbi"))  # the hashed runs cached under QLMUJOCO_CACHE_DIR


def test_an_unwritable_root_falls_back_to_the_next_one(tmp_path, monkeypatch):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    monkeypatch.setenv("QLMUJOCO_CACHE_DIR", str(blocked / "sub"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(numba.config, "CACHE_DIR", numba.config.CACHE_DIR)
    monkeypatch.setenv("NUMBA_CACHE_DIR", os.environ["NUMBA_CACHE_DIR"])
    folder = kernel_cache.configure_kernel_cache(PACKAGE_DIR)
    assert folder == tmp_path / "xdg" / "qlmujoco" / f"kernels-{source_hash()}"


def _index(folder, name, version):
    """An index file as numba writes it: a pickle of numba's version first."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_bytes(pickle.dumps(version) + b"rest")


def test_warm_means_an_index_of_this_numba_and_python_in_the_package_subfolder(tmp_path, monkeypatch):
    monkeypatch.setattr(kernel_cache, "_FOLDER", tmp_path / "kernels-x")
    (tmp_path / "kernels-x").mkdir()
    assert qlmujoco.kernel_cache_dir() == tmp_path / "kernels-x"
    assert kernel_cache.kernels_subfolder() == tmp_path / "kernels-x" / "qlmujoco"
    assert not qlmujoco.kernel_cache_is_warm()
    py = f"py{sys.version_info[0]}{sys.version_info[1]}{sys.abiflags}"
    # numba's per-path subfolder of another copy, another numba, another Python: none counts
    _index(tmp_path / "kernels-x" / "qlmujoco_0123abcd", f"grid._flood_fill-12.{py}.nbi", numba.__version__)
    _index(tmp_path / "kernels-x" / "qlmujoco", f"grid._flood_fill-12.{py}.nbi", "0.1.0")
    _index(tmp_path / "kernels-x" / "qlmujoco", "grid._flood_fill-12.py27.nbi", numba.__version__)
    (tmp_path / "kernels-x" / "qlmujoco" / f"search.bfs-3.{py}.nbi").write_bytes(b"")  # cut off
    assert not qlmujoco.kernel_cache_is_warm()
    _index(tmp_path / "kernels-x" / "qlmujoco", f"grid._flood_fill-12.{py}.nbi", numba.__version__)
    assert qlmujoco.kernel_cache_is_warm()


def test_the_subfolder_is_named_by_the_modules_place_in_the_package(tmp_path):
    assert kernel_cache.package_subfolder(PACKAGE_DIR / "grid.py") == "qlmujoco"
    assert kernel_cache.package_subfolder(PACKAGE_DIR / "fleet" / "kernels.py") == "qlmujoco.fleet"
    assert kernel_cache.package_subfolder(tmp_path / "qlmujoco" / "grid.py") is None  # another copy
    assert numba.config.CACHE_LOCATOR_CLASSES == kernel_cache.LOCATORS


TWO_COPIES = textwrap.dedent(
    """
    import sys
    sys.path.insert(0, {root!r})
    import numpy as np
    import qlmujoco
    warm = qlmujoco.kernel_cache_is_warm()
    from qlmujoco.grid import _flood_fill
    _flood_fill(np.zeros((2, 3), dtype=np.bool_), 0, 0)
    stats = _flood_fill.stats
    print(qlmujoco.__file__, warm, sum(stats.cache_hits.values()), sum(stats.cache_misses.values()))
    """
)


def _run_copy(root, cache):
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env["QLMUJOCO_CACHE_DIR"] = str(cache)
    proc = subprocess.run([sys.executable, "-c", TWO_COPIES.format(root=str(root))], capture_output=True, text=True,
                          env=env, timeout=300, cwd=root)
    assert proc.returncode == 0, proc.stderr[-2000:]
    where, warm, hits, misses = proc.stdout.split()
    assert Path(where).is_relative_to(root)
    return warm == "True", int(hits), int(misses)


def test_two_copies_of_the_same_source_at_different_paths_share_the_compiled_kernels(tmp_path):
    # A second clone or an installed wheel of the same source: the kernels compiled by the first
    # copy are loaded by the second, and "warm" (the command's "loading them from the cache")
    # is said exactly when they are.
    first, second = tmp_path / "clone_one", tmp_path / "elsewhere" / "clone_two"
    for root in (first, second):
        shutil.copytree(PACKAGE_DIR, root / "qlmujoco", ignore=shutil.ignore_patterns("__pycache__"))
    cache = tmp_path / "cache"
    assert _run_copy(first, cache) == (False, 0, 1)  # empty cache: compiled, and said so
    assert _run_copy(second, cache) == (True, 1, 0)  # the other path: loaded, and said so
    (second / "qlmujoco" / "grid.py").write_text((second / "qlmujoco" / "grid.py").read_text() + "\n# edited\n")
    assert _run_copy(second, cache) == (False, 0, 1)  # another source: a new folder, compiled
    assert len(list(cache.glob("kernels-*"))) == 2


def test_the_studies_are_outside_the_hash_because_no_kernel_can_depend_on_them(tmp_path):
    # Leaving qlmujoco/studies out of the hash is safe only while no kernel can call into it: the
    # studies define no numba code, and no other module of the package imports them.
    copy = copy_package(tmp_path)
    h0 = source_hash(copy)
    study = copy / "studies" / "report.py"
    study.write_text(study.read_text() + "\n# edited\n")
    assert source_hash(copy) == h0
    for path in sorted((PACKAGE_DIR / "studies").rglob("*.py")):
        assert not re.search(r"\b(?:n?jit|vectorize|guvectorize|cfunc|jitclass)\b", path.read_text()), \
            f"{path.name} defines a numba kernel: move it out of studies/"
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        rel = path.relative_to(PACKAGE_DIR)
        if rel.parts[0] in kernel_cache.NOT_KERNEL_SOURCE or rel.name == "__main__.py":
            continue
        assert not re.search(r"^\s*(?:from|import)\b.*\bstudies\b", path.read_text(), re.M), \
            f"{rel} imports qlmujoco.studies"
