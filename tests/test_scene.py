"""Scenes compiled from grid maps: shelves, walls, targets, robot placement, export, turn safety."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from qlmujoco import scene
from qlmujoco.grid import MAPS_DIR, GridMap, load_map
from qlmujoco.path import Pose
from qlmujoco.robot import PIONEER_3DX

REPO = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p.stem for p in MAPS_DIR.glob("*.txt"))


@pytest.fixture(scope="module")
def lars1():
    return load_map("lars_map1")


def _coverage(rects, shape) -> np.ndarray:
    count = np.zeros(shape, dtype=int)
    for r0, c0, r1, c1 in rects:
        assert r0 < r1 and c0 < c1
        count[r0:r1, c0:c1] += 1
    return count


@pytest.mark.parametrize("name", SHIPPED)
def test_merged_rectangles_cover_exactly_the_obstacle_cells(name):
    grid_map = load_map(name)
    rects = scene.merge_rectangles(grid_map.obstacles)
    count = _coverage(rects, grid_map.shape)
    np.testing.assert_array_equal(count, grid_map.obstacles.astype(int))  # once each, nothing else
    assert len(rects) < int(grid_map.obstacles.sum())  # runs were merged


def test_lars_map1_obstacle_cells_by_hand(lars1):
    rects = scene.merge_rectangles(lars1.obstacles)
    # models/maps/README.md: 29 obstacles, 131 free cells.
    assert sum((r1 - r0) * (c1 - c0) for r0, c0, r1, c1 in rects) == 29
    # Five separate obstacle regions in the map text (two vertical bars, two blocks, one L), the L
    # needs two boxes: at least six, and greedy merging gives no more than that.
    assert len(rects) == 6


@settings(max_examples=60, deadline=None)
@given(arrays(bool, st.tuples(st.integers(1, 9), st.integers(1, 9))))
def test_merge_rectangles_on_random_masks(mask):
    count = _coverage(scene.merge_rectangles(mask), mask.shape)
    np.testing.assert_array_equal(count, mask.astype(int))


def _inside_eroded(grid_map, clearance, x, y) -> bool:
    """Independent definition of a shelf point: the square of half-size ``clearance`` about
    (x, y) touches only obstacle cells or the outside of the grid."""
    s = grid_map.cell_size
    r0, r1 = int(np.floor((x - clearance) / s)), int(np.floor((x + clearance) / s))
    c0, c1 = int(np.floor((y - clearance) / s)), int(np.floor((y + clearance) / s))
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            if grid_map.in_bounds((r, c)) and not grid_map.obstacles[r, c]:
                return False
    return True


@pytest.mark.parametrize("name", SHIPPED)
def test_shelf_footprints_are_the_obstacles_shrunk_by_clearance(name):
    grid_map = load_map(name)
    c = 0.08
    boxes = scene.shelf_boxes(grid_map, c)
    x_max, y_max = grid_map.extent
    # A lattice of points that avoids the box edges.
    xs = np.arange(0.004, x_max, 0.0437)
    ys = np.arange(0.006, y_max, 0.0437)
    for x in xs:
        for y in ys:
            n_in = sum(b.x0 < x < b.x1 and b.y0 < y < b.y1 for b in boxes)
            assert n_in == int(_inside_eroded(grid_map, c, x, y)), (x, y)


@settings(max_examples=25, deadline=None)
@given(
    arrays(bool, st.tuples(st.integers(1, 6), st.integers(1, 6))),
    st.floats(0.0, 0.2),
)
def test_shelf_footprints_on_random_maps(mask, clearance):
    if mask.all():
        mask[0, 0] = False
    free = tuple(int(v) for v in np.argwhere(~mask)[0])
    grid_map = GridMap(obstacles=mask, targets=(free,))
    boxes = scene.shelf_boxes(grid_map, clearance)
    x_max, y_max = grid_map.extent

    def on_an_edge(v):  # a strip edge: cell edge, or clearance inside it
        u = v % 0.5
        return min(u, abs(u - clearance), abs(u - 0.5 + clearance), 0.5 - u) < 1e-6

    for x in np.arange(0.0113, x_max, 0.0613):
        for y in np.arange(0.0071, y_max, 0.0613):
            if on_an_edge(x) or on_an_edge(y):
                continue
            n_in = sum(b.x0 < x < b.x1 and b.y0 < y < b.y1 for b in boxes)
            assert n_in == int(_inside_eroded(grid_map, clearance, x, y)), (x, y)


def _box_distance(px, py, pos, size) -> float:
    dx = max(abs(px - pos[0]) - size[0], 0.0)
    dy = max(abs(py - pos[1]) - size[1], 0.0)
    return float(np.hypot(dx, dy))


@pytest.mark.parametrize("name", SHIPPED)
def test_every_free_cell_centre_clears_shelves_and_walls(name):
    grid_map = load_map(name)
    model = scene.compile_scene(grid_map)
    ids = scene.obstacle_geom_ids(model)
    assert len(ids) == 4 + len(scene.shelf_boxes(grid_map))
    for cell in grid_map.free_cells:
        x, y = grid_map.cell_to_world(cell)
        d = min(_box_distance(x, y, model.geom_pos[i], model.geom_size[i]) for i in ids)
        assert d >= 0.25 + scene.DEFAULT_CLEARANCE - 1e-9, cell
    for r, c in np.argwhere(grid_map.obstacles):  # every obstacle cell holds a shelf
        x, y = grid_map.cell_to_world((r, c))
        assert min(_box_distance(x, y, model.geom_pos[i], model.geom_size[i]) for i in ids) == 0.0


def test_default_clearance_exceeds_the_chassis_sweep():
    spec = importlib.util.spec_from_file_location("make_chassis", scene.ROBOT_DIR / "make_chassis.py")
    make_chassis = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make_chassis)
    mesh = trimesh.load(scene.ROBOT_DIR / "assets" / "chassis.stl")
    sweep = make_chassis.sweep_radius(mesh)
    assert sweep == pytest.approx(scene.SWEEP_RADIUS, abs=1e-6)
    wheel_reach = np.hypot(PIONEER_3DX.wheel_radius, PIONEER_3DX.track / 2 + 0.0235)
    assert wheel_reach < sweep
    assert 0.25 + scene.DEFAULT_CLEARANCE > sweep + 0.05  # margin for a 5 cm arrival radius


@pytest.mark.parametrize("start", [Pose(0, 0, 0), Pose(5, 2, 1), Pose(15, 9, 2), Pose(9, 7, 3)])
def test_robot_starts_at_the_cell_centre_and_heading(lars1, start):
    model = scene.compile_scene(lars1, start)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    body = model.body(scene.ROBOT_BODY).id
    x, y = 0.5 * start.row + 0.25, 0.5 * start.col + 0.25  # the convention of models/maps/README.md
    np.testing.assert_allclose(data.xpos[body][:2], [x, y], atol=1e-9)
    heading = data.xmat[body].reshape(3, 3)[:, 0]  # the chassis's +x axis in the world
    np.testing.assert_allclose(heading, [np.cos(start.heading * np.pi / 2), np.sin(start.heading * np.pi / 2), 0], atol=1e-9)


def test_set_robot_pose(lars1):
    model = scene.compile_scene(lars1)
    data = mujoco.MjData(model)
    data.qvel[:] = 1.0
    scene.set_robot_pose(model, data, 2.75, 1.25, -np.pi / 2)
    body = model.body(scene.ROBOT_BODY).id
    np.testing.assert_allclose(data.xpos[body], [2.75, 1.25, 0.0], atol=1e-9)
    np.testing.assert_allclose(data.xmat[body].reshape(3, 3)[:, 0], [0, -1, 0], atol=1e-9)
    assert not np.any(data.qvel)


def test_names_the_simulator_relies_on(lars1):
    model = scene.compile_scene(lars1)
    for name in (scene.LEFT_ACTUATOR, scene.RIGHT_ACTUATOR):
        model.actuator(name)
    for name in (scene.LEFT_JOINT, scene.RIGHT_JOINT):
        model.joint(name)
    model.body(scene.ROBOT_BODY)
    model.camera("top")
    model.camera("follow")
    # The scene's follow camera rides on the chassis (the videos use a smoothed copy of it).
    assert model.cam_bodyid[model.camera("follow").id] == model.body(scene.ROBOT_BODY).id
    for side in ("top", "bottom", "left", "right"):
        model.geom(f"wall_{side}")
    model.geom("floor")
    robot = set(scene.robot_geom_ids(model))
    assert robot == {i for i in range(model.ngeom) if model.geom_bodyid[i] != 0}
    assert not robot & set(scene.obstacle_geom_ids(model))


def test_target_markers_do_not_collide(lars1):
    model = scene.compile_scene(lars1)
    for k, cell in enumerate(lars1.targets, start=1):
        g = model.geom(f"target_{k}")
        assert g.contype == 0 and g.conaffinity == 0
        np.testing.assert_allclose(g.pos[:2], [0.5 * cell[0] + 0.25, 0.5 * cell[1] + 0.25])
    with pytest.raises(KeyError):
        model.geom(f"target_{lars1.n_targets + 1}")


def test_export_reloads_from_any_directory(tmp_path, lars1):
    out = tmp_path / "sub" / "scene.xml"
    subprocess.run(
        [sys.executable, "-m", "qlmujoco.scene", str(MAPS_DIR / "lars_map1.txt"), "-o", str(out),
         "--start", "5", "2", "1"],
        check=True, cwd=REPO, capture_output=True,
    )
    assert [p.name for p in out.parent.iterdir()] == ["scene.xml"]  # no temporary left, no assets
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "import mujoco, sys; m = mujoco.MjModel.from_xml_path(sys.argv[1]);"
        "print(m.nbody, m.ngeom, m.nmesh, m.nu, m.body('chassis').pos[0], m.body('chassis').pos[1])"
    )
    got = subprocess.run([sys.executable, "-c", code, str(out)], check=True, cwd=elsewhere,
                         capture_output=True, text=True).stdout.split()
    model = scene.compile_scene(lars1, Pose(5, 2, 1))
    assert [int(v) for v in got[:4]] == [model.nbody, model.ngeom, model.nmesh, model.nu]
    assert [float(v) for v in got[4:]] == pytest.approx([2.75, 1.25])


def test_bad_input_names_the_parameter(tmp_path, lars1):
    with pytest.raises(ValueError, match="start"):
        scene.build_scene(lars1, Pose(1, 6, 0))  # an obstacle
    with pytest.raises(ValueError, match="start"):
        scene.build_scene(lars1, Pose(16, 0, 0))  # outside the grid
    with pytest.raises(ValueError, match="clearance"):
        scene.build_scene(lars1, clearance=0.3)
    bad = subprocess.run([sys.executable, "-m", "qlmujoco.scene", "no_such_map", "-o", str(tmp_path / "x.xml")],
                         cwd=REPO, capture_output=True, text=True)
    assert bad.returncode == 2 and "map" in bad.stderr and "no_such_map" in bad.stderr
    bad = subprocess.run([sys.executable, "-m", "qlmujoco.scene", "lars_map1", "-o", str(tmp_path / "x.xml"),
                          "--start", "1", "6", "0"], cwd=REPO, capture_output=True, text=True)
    assert bad.returncode == 2 and "start" in bad.stderr
    assert not (tmp_path / "x.xml").exists()


def _obstacle_contacts_in_a_full_turn(grid_map, cell, **kw) -> int:
    """Spin in place at ``cell`` with opposite wheel commands for a bit more than a full turn;
    return the number of steps with a robot-obstacle contact."""
    model = scene.compile_scene(grid_map, Pose(cell[0], cell[1], 0), **kw)
    data = mujoco.MjData(model)
    obstacles = set(scene.obstacle_geom_ids(model))
    robot = set(scene.robot_geom_ids(model))
    omega = 6.0
    rate = 2 * PIONEER_3DX.wheel_radius * omega / PIONEER_3DX.track
    data.ctrl[model.actuator(scene.LEFT_ACTUATOR).id] = -omega
    data.ctrl[model.actuator(scene.RIGHT_ACTUATOR).id] = omega
    hits = 0
    for _ in range(int(1.15 * 2 * np.pi / rate / model.opt.timestep)):
        mujoco.mj_step(model, data)
        pairs = {(int(c.geom1), int(c.geom2)) for c in data.contact[: data.ncon]}
        hits += any((a in robot and b in obstacles) or (b in robot and a in obstacles) for a, b in pairs)
    return hits


@pytest.mark.parametrize(
    "cell",
    [
        (5, 2),  # between two shelves, one free cell wide
        (9, 7),  # inside corner of the L-shaped shelf
        (0, 0),  # arena corner: two walls
        (15, 5),  # border cell: one wall
    ],
)
def test_turning_in_place_touches_nothing(lars1, cell):
    assert _obstacle_contacts_in_a_full_turn(lars1, cell) == 0


def test_turn_check_detects_contact_without_clearance(lars1):
    """The same check, with shelves flush with their cells: the 0.2725 m sweep hits them."""
    assert _obstacle_contacts_in_a_full_turn(lars1, (5, 2), clearance=0.0) > 0
