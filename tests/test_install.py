"""A non-editable install works outside the checkout: the wheel built from pyproject.toml holds the
package, its models and maps (from the checkout's top-level ``models/``) and the LICENSE, and its console script runs.

To stay cheap, the scratch venv borrows the running environment's installed dependencies through
a ``.pth`` line and installs only the qlmujoco wheel (``--no-deps``): building and installing it
took 20 s at a load average of 5, where a full ``pip install .`` into a fresh venv, unpacking
numba, MuJoCo and matplotlib again, took 55 s at a load of 2. The dependency list itself is what
the README's install commands resolve on every CI run. The venv runs from a folder outside the
checkout, so nothing can be imported from the working tree.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from qlmujoco.kernel_cache import source_hash
from qlmujoco.studies.commands import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.install


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(venv folder, wheel) of qlmujoco built from a copy of the checkout and installed in a
    scratch venv."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "LICENSE"):
        shutil.copy2(ROOT / name, src / name)
    for name in ("qlmujoco", "models"):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    stray = src / "models" / "pioneer3dx" / "__pycache__"  # as importing make_chassis.py leaves it
    stray.mkdir()
    (stray / "make_chassis.cpython-311.pyc").write_bytes(b"not shipped")
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(pip + ["wheel", "--no-deps", "-w", str(tmp / "dist"), str(src)], check=True, cwd=tmp)
    (wheel,) = (tmp / "dist").glob("qlmujoco-*.whl")
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                               capture_output=True, text=True, check=True).stdout.strip())
    (site / "borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(pip + ["--python", str(py), "install", "--no-deps", str(wheel)], check=True, cwd=tmp)
    return venv, wheel


def _run(*args, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300)


def test_the_wheel_holds_the_package_data_and_the_license_but_no_experiments(installed):
    _, wheel = installed
    names = zipfile.ZipFile(wheel).namelist()
    # the checkout's top-level models/ folder, shipped as the package data of qlmujoco.models
    assert "qlmujoco/models/maps/lars_map1.txt" in names and "qlmujoco/models/maps/fleet/library_2floor.txt" in names
    assert "qlmujoco/models/pioneer3dx/pioneer3dx.xml" in names and "qlmujoco/models/pioneer3dx/assets/chassis.stl" in names
    assert not any("__pycache__" in n or n.endswith(".pyc") for n in names)
    assert any(n.startswith("qlmujoco-0.1.0.dist-info/") and n.endswith("LICENSE") for n in names)
    assert not any(n.startswith(("experiments/", "tests/")) for n in names)


def test_the_console_script_lists_every_command_and_runs_one(installed, tmp_path):
    venv, _ = installed
    script = venv / "bin" / "qlmujoco"
    assert script.is_file()
    out = _run(script, "--help", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    listed = [line.split()[0] for line in out.stdout.splitlines() if line.startswith("  ")]
    assert listed == list(COMMANDS)
    # the same list from `python -m qlmujoco`, whose usage line names it as typed
    as_module = _run(venv / "bin" / "python", "-m", "qlmujoco", "--help", cwd=tmp_path).stdout
    assert out.stdout.startswith("usage: qlmujoco NAME") and as_module.startswith("usage: python -m qlmujoco NAME")
    assert as_module.splitlines()[1:] == out.stdout.splitlines()[1:]
    bad = _run(script, "no_such_command", cwd=tmp_path)
    assert bad.returncode == 2 and "unknown command 'no_such_command'" in bad.stderr
    # A tiny command: the installed package (not the checkout) loads a shipped map and the robot
    # model from its package data and writes the scene; MuJoCo compiles it.
    check = ("import qlmujoco, sys; from importlib.util import find_spec; from qlmujoco import grid, scene; "
             "print(qlmujoco.__file__); print(find_spec('experiments')); print(grid.MAPS_DIR); print(scene.ROBOT_DIR)")
    where = _run(venv / "bin" / "python", "-c", check, cwd=tmp_path).stdout.split("\n")
    package = Path(where[0]).parent
    assert package.is_relative_to(venv) and where[1] == "None"
    assert Path(where[2]) == package / "models" / "maps" and Path(where[3]) == package / "models" / "pioneer3dx"
    # The same source hash as this checkout's, so the installed package and the checkout share one
    # folder of compiled kernels (and PackageCacheLocator makes its files the same at any path).
    installed_hash = _run(venv / "bin" / "python", "-c", "from qlmujoco.kernel_cache import source_hash; "
                          "print(source_hash())", cwd=tmp_path).stdout.strip()
    assert installed_hash == source_hash()
    scene = _run(venv / "bin" / "python", "-m", "qlmujoco.scene", "lars_map1", "-o", "scene.xml", cwd=tmp_path)
    assert scene.returncode == 0, scene.stderr
    load = _run(venv / "bin" / "python", "-c",
                "import qlmujoco, mujoco; m = mujoco.MjModel.from_xml_path('scene.xml'); print(m.nbody)", cwd=tmp_path)
    assert load.returncode == 0 and int(load.stdout) > 1, load.stderr
    study = _run(script, "lars_map1", "--help", cwd=tmp_path)
    assert study.returncode == 0 and "--seeds" in study.stdout, study.stderr
    assert study.stdout.startswith("usage: qlmujoco lars_map1 "), study.stdout  # named as typed
