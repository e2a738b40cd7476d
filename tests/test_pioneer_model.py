"""The Pioneer 3-DX MJCF model: it compiles, is stable, and moves as a differential drive should."""

from __future__ import annotations

import importlib.util

import mujoco
import numpy as np
import pytest
import trimesh

from qlmujoco.robot import PIONEER_3DX
from qlmujoco.scene import ROBOT_DIR

MODEL_DIR = ROBOT_DIR
R = PIONEER_3DX.wheel_radius
TRACK = PIONEER_3DX.track


def _load_make_chassis():
    spec = importlib.util.spec_from_file_location("make_chassis", MODEL_DIR / "make_chassis.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(MODEL_DIR / "scene.xml"))


def _yaw(qpos: np.ndarray) -> float:
    w, _, _, z = qpos[3:7]
    return 2.0 * np.arctan2(z, w)


def _drive(model, left: float, right: float, settle: float, measure: float):
    """Command constant wheel speeds (rad/s); after ``settle`` s record ``measure`` s of
    (time, x, y, unwrapped yaw)."""
    data = mujoco.MjData(model)
    data.ctrl[:] = [left, right]
    mujoco.mj_step(model, data, int(round(settle / model.opt.timestep)))
    rows = []
    for _ in range(int(round(measure / model.opt.timestep))):
        mujoco.mj_step(model, data)
        rows.append((data.time, data.qpos[0], data.qpos[1], _yaw(data.qpos)))
    out = np.array(rows)
    out[:, 3] = np.unwrap(out[:, 3])
    return out


def test_names_and_limits(model):
    for name in ("chassis", "left_wheel", "right_wheel", "caster"):
        assert model.body(name).id > 0
    for name in ("left_wheel", "right_wheel"):
        assert model.jnt_type[model.joint(name).id] == mujoco.mjtJoint.mjJNT_HINGE
    assert model.jnt_type[model.body_jntadr[model.body("chassis").id]] == mujoco.mjtJoint.mjJNT_FREE
    for name in ("left_wheel_vel", "right_wheel_vel"):
        act = model.actuator(name)
        np.testing.assert_allclose(act.ctrlrange, [-PIONEER_3DX.max_wheel_speed, PIONEER_3DX.max_wheel_speed])
        # A velocity actuator: force = kv * (ctrl - qvel).
        assert act.gainprm[0] > 0 and act.biasprm[2] == -act.gainprm[0]


def test_geometry_matches_kinematics(model):
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    left = data.xpos[model.body("left_wheel").id]
    right = data.xpos[model.body("right_wheel").id]
    assert np.linalg.norm(left - right) == pytest.approx(TRACK)
    assert left[2] == pytest.approx(R) and right[2] == pytest.approx(R)
    for name in ("left_wheel_collision", "right_wheel_collision"):
        assert model.geom_size[model.geom(name).id][0] == pytest.approx(R)


def test_total_mass_is_datasheet_mass(model):
    assert mujoco.mj_getTotalmass(model) == pytest.approx(9.0, rel=0.03)


def test_chassis_inertia_is_the_meshs(model):
    """MuJoCo computes the chassis inertia from the mesh; trimesh must agree."""
    mesh = trimesh.load(MODEL_DIR / "assets" / "chassis.stl")
    body = model.body("chassis").id
    mass = model.body_mass[body]
    mesh.density = mass / mesh.volume
    np.testing.assert_allclose(model.body_ipos[body], mesh.center_mass, atol=1e-6)
    expected = np.sort(np.linalg.eigvalsh(mesh.moment_inertia))
    np.testing.assert_allclose(np.sort(model.body_inertia[body]), expected, rtol=1e-4)


def test_make_chassis_regenerates_the_committed_mesh(tmp_path):
    make_chassis = _load_make_chassis()
    out = make_chassis.write_chassis(tmp_path / "chassis.stl")
    new, committed = out.read_bytes(), (MODEL_DIR / "assets" / "chassis.stl").read_bytes()
    assert len(new) == len(committed)
    # Binary STL: an 84-byte header, then 50 bytes a triangle (normal, 3 vertices, float32; 2 spare).
    record = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attr", "<u2")])
    a = np.frombuffer(new, dtype=record, offset=84)
    b = np.frombuffer(committed, dtype=record, offset=84)
    np.testing.assert_allclose(a["vertices"], b["vertices"], atol=1e-6)  # same triangles, same order


def test_chassis_outline_is_the_datasheet_footprint():
    mesh = trimesh.load(MODEL_DIR / "assets" / "chassis.stl")
    assert mesh.is_watertight
    lo, hi = mesh.bounds
    assert hi[0] - lo[0] == pytest.approx(0.455, abs=1e-3)  # length
    assert hi[2] == pytest.approx(0.237, abs=1e-3)  # height
    # Body plus wheels span about the datasheet width, 0.381 m.
    assert 2 * (TRACK / 2 + 0.0235) == pytest.approx(0.381, abs=0.01)
    assert hi[1] - lo[1] < 0.381
    # Rounded nose and tail: narrower at the tips than across the middle.
    near_nose = mesh.vertices[mesh.vertices[:, 0] > hi[0] - 0.02]
    assert np.ptp(near_nose[:, 1]) < 0.5 * (hi[1] - lo[1])


def test_random_commands_are_stable(model):
    """Menagerie-style: one second of random in-range wheel commands, no warning, no NaN."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(int(round(1.0 / model.opt.timestep))):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)
    assert np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))
    for i in range(mujoco.mjtWarning.mjNWARNING.value):
        assert data.warning[i].number == 0, mujoco.mjtWarning(i).name
    assert abs(data.qpos[2]) < 0.01  # still on the ground


@pytest.mark.parametrize("omega", [2.0, 8.0])
def test_equal_commands_drive_straight_at_r_omega(model, omega):
    out = _drive(model, omega, omega, settle=0.6, measure=1.0)
    t, x, y, yaw = out.T
    speed = (x[-1] - x[0]) / (t[-1] - t[0])
    assert speed == pytest.approx(R * omega, rel=0.05)
    assert abs(y[-1]) < 1e-3 and abs(yaw[-1]) < 1e-3


def test_positive_command_drives_forward(model):
    out = _drive(model, 3.0, 3.0, settle=0.0, measure=0.5)
    assert out[-1, 1] > 0.05  # +x is forward


@pytest.mark.parametrize("omega", [2.0, 6.0])
def test_opposite_commands_spin_in_place(model, omega):
    out = _drive(model, -omega, omega, settle=0.5, measure=1.5)
    t, x, y, yaw = out.T
    rate = (yaw[-1] - yaw[0]) / (t[-1] - t[0])
    assert rate == pytest.approx(2 * R * omega / TRACK, rel=0.03)  # left turn for right > left
    # The axle midpoint stays put (a little drift: the centre of mass lies behind the axle).
    assert np.max(np.hypot(x, y)) < 0.015


def test_collision_filter(model):
    """Wheels and caster touch only the ground, the body only obstacles (contype/conaffinity)."""
    ground = dict(contype=1, conaffinity=0)
    obstacle = dict(contype=2, conaffinity=0)

    def collides(geom, other):
        g = model.geom(geom)
        return bool(g.contype & other["conaffinity"] or other["contype"] & g.conaffinity)

    for geom in ("left_wheel_collision", "right_wheel_collision", "caster_collision"):
        assert collides(geom, ground) and not collides(geom, obstacle)
    assert collides("chassis_collision", obstacle) and not collides("chassis_collision", ground)
    robot = [i for i in range(model.ngeom) if model.geom_bodyid[i] != 0]
    for i in robot:
        for j in robot:
            assert not (model.geom_contype[i] & model.geom_conaffinity[j])
    visual = [i for i in robot if model.geom(i).name.endswith("_visual")]
    assert visual and all(model.geom_contype[i] == 0 == model.geom_conaffinity[i] for i in visual)


def test_robot_contacts_use_the_robot_friction(model):
    """The wheels' and caster's priority makes their condim 3 and friction win over the floor's
    (MuJoCo otherwise takes the larger of each), so halving a coefficient halves it."""
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, 100)
    floor = model.geom("floor").id
    assert data.ncon == 3
    for i in range(data.ncon):
        c = data.contact[i]
        robot_geom = c.geom[1] if c.geom[0] == floor else c.geom[0]
        assert model.geom_priority[robot_geom] > model.geom_priority[floor]
        # the tyre scrub is the tendon tyre_scrub, not torsional contact friction; the caster
        # rolls: a frictionless contact (its rolling resistance is in the hinges and the tendon)
        assert c.dim == (1 if model.geom(robot_geom).name == "caster_collision" else 3)
        # contact friction: (tangent 1, tangent 2, torsional, rolling 1, rolling 2)
        if c.dim == 3:
            np.testing.assert_allclose(c.friction[:2], model.geom_friction[robot_geom][[0, 0]])
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
