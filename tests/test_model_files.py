"""The robot model and the maps live in the checkout's top-level models/ (MuJoCo Menagerie's layout)
and inside the package once installed; the package finds them in either place."""

import shutil
import subprocess
from pathlib import Path

import mujoco
import pytest

from qlmujoco import grid, model_files, runs, scene
from qlmujoco.model_files import MARKER, find_models_dir

REPO = Path(__file__).resolve().parents[1]


def _models(folder: Path) -> Path:
    (folder / MARKER).parent.mkdir(parents=True)
    (folder / MARKER).write_text("<mujoco/>")
    return folder


def test_an_installed_package_uses_its_own_models_before_a_folder_beside_it(tmp_path):
    package = tmp_path / "qlmujoco"
    package.mkdir()
    beside = _models(tmp_path / "models")
    assert find_models_dir(package) == beside  # a checkout: models/ beside the package
    inside = _models(package / "models")
    assert find_models_dir(package) == inside  # installed: the package data wins


def test_a_models_folder_without_the_robot_is_not_taken(tmp_path):
    package = tmp_path / "qlmujoco"
    (package / "models" / "pioneer3dx" / "__pycache__").mkdir(parents=True)  # an old checkout's leftover
    beside = _models(tmp_path / "models")
    assert find_models_dir(package) == beside
    shutil.rmtree(beside)
    # neither: the installed place, so that a missing file's error names it
    assert find_models_dir(package) == package / "models"


def test_this_checkout_reads_the_top_level_models_folder():
    assert model_files.MODELS_DIR == REPO / "models"
    assert grid.MAPS_DIR == REPO / "models" / "maps" and scene.ROBOT_DIR == REPO / "models" / "pioneer3dx"
    assert not (REPO / "qlmujoco" / "models" / MARKER).exists()
    assert grid.load_map("lars_map1").name == "lars_map1"


def test_no_model_or_map_file_is_left_inside_the_package_folder():
    # A branch that added a new folder under the old qlmujoco/models/ (say maps/league/) merges
    # without a word and leaves it there, where MAPS_DIR does not look and the wheel does not ship.
    old = REPO / "qlmujoco" / "models"
    left = sorted(p.relative_to(REPO).as_posix() for p in old.rglob("*")
                  if p.is_file() and "__pycache__" not in p.parts) if old.exists() else []
    assert not left, (f"{len(left)} file{'' if len(left) == 1 else 's'} under qlmujoco/models/, e.g. {left[0]}: "
                      "move them to the top-level models/ (git mv qlmujoco/models/maps/X models/maps/X)")


KNOWING = ("tests/test_model_files.py", "tests/test_install.py")
"""Files that name qlmujoco/models/ on purpose: this test, and the wheel's file names."""


def test_no_file_names_the_old_place_of_the_models():
    # Docs and doc strings name models/ (the checkout's); qlmujoco/models/ only as the installed
    # package's place. A branch written before the move and merged after it may bring the old name.
    files = subprocess.run(["git", "ls-files", "*.py", "*.md", "*.toml", "*.txt", "*.cfg", "*.yml"], cwd=REPO,
                           capture_output=True, text=True)
    if files.returncode != 0:
        pytest.skip("not a git checkout")
    stale = [f"{name}:{i}" for name in files.stdout.split() if name not in KNOWING
             and (REPO / name).is_file()
             for i, line in enumerate((REPO / name).read_text(encoding="utf-8", errors="replace").splitlines(), 1)
             if "qlmujoco/models/" in line and "install" not in line.lower()]
    assert not stale, f"qlmujoco/models/ named where models/ is meant: {', '.join(stale[:10])}"


def test_the_robots_scene_loads_from_the_checkout_as_in_menagerie():
    # models/pioneer3dx/scene.xml includes pioneer3dx.xml and finds assets/ by relative paths
    model = mujoco.MjModel.from_xml_path(str(REPO / "models" / "pioneer3dx" / "scene.xml"))
    assert model.body(scene.ROBOT_BODY).id > 0 and model.nmesh == 1


@pytest.fixture
def robot_copy(tmp_path, monkeypatch):
    copy = tmp_path / "pioneer3dx"
    shutil.copytree(scene.ROBOT_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    monkeypatch.setattr(runs, "ROBOT_DIR", copy)
    return copy


def test_the_run_key_hash_covers_the_model_but_not_its_readme_or_byte_code(robot_copy):
    h0 = runs._code_hash()
    assert h0 == runs.CODE_HASH  # the copy hashes as the original: content, not place
    (robot_copy / "__pycache__").mkdir()
    (robot_copy / "__pycache__" / "make_chassis.cpython-311.pyc").write_bytes(b"byte code")
    (robot_copy / "README.md").write_text("edited")
    assert runs._code_hash() == h0  # pip compiles byte code at install; a README edit changes no run
    xml = robot_copy / "pioneer3dx.xml"
    xml.write_text(xml.read_text().replace("</mujoco>", "<!-- edited --></mujoco>"))
    assert runs._code_hash() != h0
