"""Closed-loop MuJoCo runs against geometry and physics expectations."""

import math

import mujoco
import numpy as np
import pytest

from qlmujoco import Path, Pose, parse_map, path_from_actions
from qlmujoco.drive import DriveLoop
from qlmujoco.energy import CASTER_LOAD, PIONEER_FRICTION
from qlmujoco.control import LOOKAHEAD, SPEED, VectorFieldController, WaypointController
from qlmujoco.robot import PIONEER_3DX
from qlmujoco.scene import compile_scene
from qlmujoco.simulate import (
    TRAJECTORY_COLUMNS,
    load_trajectory_csv,
    nominal_time,
    polyline_distance,
    simulate,
)

OPEN = parse_map("......\n......\n......\n......\n.....1\n", name="open")
WALLED = parse_map(".....\n.....\n..#..\n.....\n....1\n", name="walled")
STRIP = parse_map("..........\n.........1\n..........\n", name="strip")

# Kinematic corner cut of a control point d ahead of the axle at a 90-degree corner: the axle's
# tractrix comes 0.482 d = 4.8 cm off the polyline (see tests/test_control.py). In MuJoCo the
# wheels lag their commands (~20 ms) and the contacts give a little; allow 1 cm on top.
CORNER_BOUND = 0.482 * LOOKAHEAD + 0.01


@pytest.fixture(scope="module")
def open_model():
    return compile_scene(OPEN)


@pytest.fixture(scope="module")
def strip_model():
    return compile_scene(STRIP)


def with_target(grid, cell):
    """``grid`` with its one target moved to ``cell`` (a complete plan must end on a target)."""
    rows = ["".join("#" if grid.obstacles[r, c] else "." for c in range(grid.cols)) for r in range(grid.rows)]
    r, c = cell
    rows[r] = rows[r][:c] + "1" + rows[r][c + 1 :]
    return parse_map("\n".join(rows) + "\n", name=f"{grid.name}_{r}_{c}")


OPEN_L = with_target(OPEN, (3, 3))
STRIP_2 = with_target(STRIP, (1, 2))
OPEN_R = with_target(OPEN, (1, 2))


def l_path():
    # (1,1) -> (3,1) along +x, left turn, -> (3,3) along +y.
    return path_from_actions(OPEN_L, Pose(1, 1, 0), [0, 0, 1, 0, 0])


def reversal_path():
    # (1,1) -> (3,1), turn around, back to (1,1), then one cell along +y.
    return path_from_actions(OPEN_R, Pose(1, 1, 0), [0, 0, 1, 1, 0, 0, 2, 0])


def grid_of(path):
    return OPEN_L if path.poses[-1, 1] == 3 else OPEN_R


class Scripted:
    """Sends (duration s, left, right) wheel speeds in turn, then zeros; never finishes."""

    done = False

    def __init__(self, script, control_dt=0.05):
        self.script, self.dt = script, control_dt

    def reset(self, waypoints):
        self.t = 0.0

    def __call__(self, x, y, yaw):
        self.t += self.dt
        end = 0.0
        for duration, left, right in self.script:
            end += duration
            if self.t <= end + 1e-9:
                return left, right
        return 0.0, 0.0


class Constant:
    """A controller that sends fixed wheel speeds and never finishes."""

    done = False

    def __init__(self, left=0.0, right=0.0):
        self.cmd = (left, right)

    def reset(self, waypoints):
        pass

    def __call__(self, x, y, yaw):
        return self.cmd


def test_vector_field_follows_an_l_path(open_model):
    path = l_path()
    r = simulate(OPEN_L, path, VectorFieldController(), model=open_model)
    assert r.success and r.failure is None and r.contacts == 0
    assert r.tracking_max < CORNER_BOUND
    assert r.tracking_rms < 0.015
    w = path.waypoints(OPEN_L)
    cp = np.array([r.x[-1] + LOOKAHEAD * math.cos(r.yaw[-1]), r.y[-1] + LOOKAHEAD * math.sin(r.yaw[-1])])
    assert np.linalg.norm(cp - w[-1]) <= 0.05 + 1e-9
    # It starts at the start pose and takes about as long as the control point needs for the 2 m.
    assert (r.t[0], r.x[0], r.y[0], r.yaw[0]) == pytest.approx((0.0, *w[0], 0.0), abs=1e-3)
    assert r.time == pytest.approx((2.0 - LOOKAHEAD - 0.05) / SPEED, rel=0.1)
    assert r.distance == pytest.approx(2.0 - 2 * LOOKAHEAD, abs=0.1)


def test_vector_field_follows_a_reversal(open_model):
    path = reversal_path()
    r = simulate(OPEN_R, path, VectorFieldController(), model=open_model)
    assert r.success and r.contacts == 0
    # Out to B = (1.75, 0.75): the axle is d short of it when the control point gets there and the
    # field turns back; the command then takes the latency to arrive and the robot stops at the
    # firmware's deceleration: v * latency + v^2 / (2 a) further.
    loop = DriveLoop()
    overshoot = SPEED * loop.latency + SPEED**2 / (2 * loop.linear_decel)
    assert 1.75 - LOOKAHEAD - 0.01 < r.x.max() < 1.75 - LOOKAHEAD + overshoot + 0.01
    assert r.yaw.max() > math.pi - 0.3  # it turned around (left) rather than backing up
    assert r.tracking_max < CORNER_BOUND and r.tracking_rms < 0.015


def test_waypoint_controller_reaches_the_end(open_model):
    for path in (l_path(), reversal_path()):
        r = simulate(grid_of(path), path, WaypointController(), model=open_model)
        assert r.success, r.failure
        # It heads straight at each next waypoint from 5 cm before the last: larger corner cuts.
        assert r.tracking_max < 0.10


def test_driving_through_a_shelf_is_a_collision():
    # A path made by hand straight through the obstacle cell (2, 2); a planner would never give it.
    poses = np.array([(0, 2, 0), (1, 2, 0), (2, 2, 0), (3, 2, 0), (4, 2, 0)], dtype=np.int64)
    path = Path("manual", Pose(0, 2, 0), np.zeros(4, dtype=np.int8), poses, 0, 0)
    model = compile_scene(WALLED)
    r = simulate(WALLED, path, VectorFieldController(), model=model)
    assert not r.success
    assert r.failure.startswith("collision with shelf_")
    assert r.contacts == 1
    # The shelf face stands 8 cm inside cell (2, 2), x = 1.08 m; the nose is 0.1825 m ahead of the axle.
    assert r.x[-1] == pytest.approx(1.08 - 0.1825, abs=0.01)
    # Going on regardless, the robot keeps pushing and the run ends on the time limit, still failed.
    r = simulate(WALLED, path, VectorFieldController(), model=model, stop_on_collision=False, time_limit=20.0)
    assert not r.success and r.failure.startswith("collision with shelf_") and r.contacts >= 1
    assert r.time == pytest.approx(20.0, abs=0.1)


def test_at_rest_effort_and_energy_are_zero(strip_model):
    path = path_from_actions(STRIP_2, Pose(1, 0, 1), [0, 0])
    r = simulate(STRIP_2, path, Constant(), model=strip_model, time_limit=3.0)
    assert not r.success and r.failure.startswith("time limit")
    assert r.effort < 1e-3 and r.mechanical_energy < 1e-6 and r.distance < 1e-3


def straight(model, cells):
    grid = with_target(STRIP, (1, cells))
    path = path_from_actions(grid, Pose(1, 0, 1), [0] * cells)
    return simulate(grid, path, VectorFieldController(), model=model, drive_loop=DriveLoop.ideal())


def test_straight_run_effort_and_energy(strip_model):
    r_wheel = PIONEER_3DX.wheel_radius
    short, long = straight(strip_model, 2), straight(strip_model, 8)
    for r in (short, long):
        assert r.success and r.tracking_max < 0.005
        # Both wheels at v / r: sqrt(w_L^2 + w_R^2) = sqrt(2) v / r, so effort = sqrt(2) * distance / r ...
        assert r.effort == pytest.approx(math.sqrt(2) * r.distance / r_wheel, rel=0.01)
        # ... = sqrt(2) v / r * T, up to the start and the slow-down at the end.
        assert r.effort == pytest.approx(math.sqrt(2) * SPEED / r_wheel * r.time, rel=0.05)
    assert long.effort > 3 * short.effort
    # Energy: at least the kinetic energy at cruise, 1/2 M v^2 + 2 * 1/2 (I_wheel + armature) (v/r)^2.
    m = strip_model
    wheels = [m.body(n).id for n in ("left_wheel", "right_wheel")]
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in ("left_wheel", "right_wheel")]
    i_spin = sum(m.body_inertia[b][1] for b in wheels) + sum(m.dof_armature[d] for d in dofs)
    kinetic = 0.5 * m.body_mass.sum() * SPEED**2 + 0.5 * i_spin * (SPEED / r_wheel) ** 2
    assert short.energy > kinetic
    # Cruising works against the wheels' Coulomb friction (rolling resistance): torque tau_f on each
    # wheel turning distance / r, and the caster's sliding friction mu_c N_c, so the longer run
    # costs (2 tau_f / r + mu_c N_c) (d_long - d_short) more.
    tau_f = m.dof_frictionloss[dofs]
    assert tau_f.min() > 0
    resist = tau_f.sum() / r_wheel + m.geom_friction[m.geom("caster_collision").id][0] * CASTER_LOAD
    extra = resist * (long.distance - short.distance)
    assert long.mechanical_energy - short.mechanical_energy == pytest.approx(extra, rel=0.05)
    assert short.mechanical_energy == pytest.approx(kinetic + resist * short.distance, rel=0.15)


def test_nan_commands_are_a_failure(strip_model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder
    path = path_from_actions(STRIP_2, Pose(1, 0, 1), [0, 0])
    r = simulate(STRIP_2, path, Constant(math.nan, 0.0), model=strip_model, time_limit=3.0)
    assert not r.success and "mjWARN_BADCTRL" in r.failure


def test_trajectory_csv_round_trips(open_model, tmp_path):
    r = simulate(OPEN_L, l_path(), VectorFieldController(), model=open_model)
    out = r.save_csv(tmp_path / "run.csv")
    assert out.read_text().splitlines()[0] == ",".join(TRAJECTORY_COLUMNS)
    back = load_trajectory_csv(out)
    assert list(back) == list(TRAJECTORY_COLUMNS)
    for name in TRAJECTORY_COLUMNS:
        np.testing.assert_array_equal(back[name], getattr(r, name))
    assert len(r.t) == pytest.approx(r.time / r.control_dt + 1)
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_compiled_model_is_reusable(open_model):
    path = l_path()
    fresh = simulate(OPEN_L, path, VectorFieldController())  # compiled at the path's start
    reused = simulate(OPEN_L, path, VectorFieldController(), model=open_model)  # compiled at (0,0)
    assert fresh.success and reused.success
    assert reused.time == pytest.approx(fresh.time, abs=0.1)
    np.testing.assert_allclose(reused.trajectory[:50], fresh.trajectory[:50], atol=1e-6)


def test_control_rate_is_a_whole_number_of_steps(open_model):
    r = simulate(OPEN_L, l_path(), VectorFieldController(), model=open_model, control_hz=30.0)
    assert r.success
    k = round(1 / (30.0 * open_model.opt.timestep))  # 1/30 s is 3.3 steps of 10 ms: 3
    assert k != 1 / (30.0 * open_model.opt.timestep)
    assert r.control_dt == pytest.approx(k * open_model.opt.timestep)
    assert r.steps == k * (len(r.t) - 1)


def test_polyline_distance_and_nominal_time():
    w = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    pts = np.array([[0.5, 0.2], [1.3, 0.5], [2.0, 2.0], [-1.0, 0.0]])
    np.testing.assert_allclose(polyline_distance(pts, w), [0.2, 0.3, math.sqrt(2), 1.0])
    # 2 m at 0.12 m/s, a 90-degree turn at the vertex and a 180-degree one at the start, at 1.2 rad/s.
    assert nominal_time(w, math.pi, 0.12, 1.2) == pytest.approx(2 / 0.12 + (math.pi + math.pi / 2) / 1.2)


def test_after_a_mujoco_warning_the_metrics_are_nan(strip_model, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder
    path = path_from_actions(STRIP_2, Pose(1, 0, 1), [0, 0])
    w = 0.12 / PIONEER_3DX.wheel_radius
    r = simulate(STRIP_2, path, Scripted([(1.0, w, w), (1.0, math.nan, w)]), model=strip_model, time_limit=5.0)
    assert not r.success and "mjWARN_BADCTRL" in r.failure
    for name in ("distance", "effort", "mechanical_energy", "motor_energy", "battery_energy", "mean_power",
                 "tracking_rms", "tracking_max"):
        assert math.isnan(getattr(r, name)), name
    assert r.time == pytest.approx(1.05, abs=1e-9)  # the period in which the bad command was sent
    assert np.isfinite(r.trajectory).all() and r.t[-1] == pytest.approx(1.0)  # the garbage sample dropped


def test_a_blow_up_reset_by_mujoco_gives_nan_metrics_and_the_time_it_happened(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT in the working folder
    # Three solver iterations cannot hold the contacts: MuJoCo warns, resets the state (and its
    # clock) and the run stops with NaN metrics, its time the period in which it happened.
    model = compile_scene(OPEN_L)
    model.opt.iterations, model.opt.ls_iterations = 3, 5
    r = simulate(OPEN_L, l_path(), VectorFieldController(), model=model)
    assert not r.success and r.failure.startswith("MuJoCo warning") and "BADQACC" in r.failure
    assert math.isnan(r.battery_energy) and math.isnan(r.distance) and math.isnan(r.tracking_rms)
    assert r.time == pytest.approx(r.t[-1] + r.control_dt) and r.time > 0.5
    assert r.steps * model.opt.timestep == pytest.approx(r.time)


def test_a_failed_plan_is_a_failure_even_if_the_robot_gets_round():
    # Into the wall at the first step (blocked on the grid), then two cells: a collision on the grid.
    path = path_from_actions(STRIP_2, Pose(1, 0, 3), [0, 1, 1, 0, 0])
    assert path.failure == "1 collision(s)"
    r = simulate(STRIP_2, path, VectorFieldController())
    assert not r.success and r.failure == "plan failed: 1 collision(s)"
    assert r.steps > 0 and r.distance > 0.5  # it was driven all the same (for videos and checks)
    # A path that never moves and misses the target: failed, not "success at time 0".
    stuck = path_from_actions(STRIP_2, Pose(1, 0, 3), [0])
    r = simulate(STRIP_2, stuck, VectorFieldController())
    assert not r.success and r.failure.startswith("plan failed: 1 collision(s)")


@pytest.mark.parametrize("name, value", [("time_limit", math.inf), ("time_limit", math.nan), ("time_limit", 0.0),
                                         ("time_limit", -1.0), ("timestep", 0.0), ("timestep", math.nan),
                                         ("timestep", -0.005), ("timestep", math.inf), ("control_hz", math.nan),
                                         ("control_hz", math.inf), ("timestep", "fast")])
def test_bad_numbers_are_refused_by_name(open_model, name, value):
    before = open_model.opt.timestep
    with pytest.raises(ValueError, match=name):
        simulate(OPEN_L, l_path(), Constant(1.0, 1.0), model=open_model, **{name: value})
    assert open_model.opt.timestep == before


def test_an_interrupt_propagates_and_leaves_the_model_as_it_was(open_model):
    class Interrupting(VectorFieldController):
        calls = 0

        def __call__(self, x, y, yaw):
            self.calls += 1
            if self.calls == 30:
                raise KeyboardInterrupt
            return super().__call__(x, y, yaw)

    before = open_model.opt.timestep
    with pytest.raises(KeyboardInterrupt):
        simulate(OPEN_L, l_path(), Interrupting(), model=open_model, timestep=0.002)
    assert open_model.opt.timestep == before
    again = simulate(OPEN_L, l_path(), VectorFieldController(), model=open_model)
    fresh = simulate(OPEN_L, l_path(), VectorFieldController(), model=compile_scene(OPEN_L))
    np.testing.assert_allclose(again.trajectory, fresh.trajectory, atol=1e-9)


def test_tracking_error_of_an_arc_against_its_closed_form(strip_model):
    # Constant wheel speeds drive a circle of radius rho = v / omega tangent to the path (the +y
    # line x = 0.75 m): its distance to the line is e(t) = rho (1 - cos(omega t)). The RMS is over
    # time, sqrt(mean e^2); its mean would be 25 % lower, its value at the end the maximum.
    grid = with_target(STRIP, (1, 9))
    path = path_from_actions(grid, Pose(1, 0, 1), [0] * 9)
    v, omega = 0.12, 0.06  # rho = 2 m, 0.3 rad in 5 s: e(5 s) = 8.9 cm
    r = simulate(grid, path, Constant(*PIONEER_3DX.wheel_speeds(v, omega)), model=strip_model, time_limit=5.0,
                 drive_loop=DriveLoop.ideal())
    v_run = r.v[5:].mean()
    omega_run = r.omega[5:].mean()  # the servos reach their speeds within 2 samples
    # Slow: the scrub tendon loads each wheel with scrub_torque * r / track, and each velocity
    # servo gives way by its torque / kv, so the wheels' speed difference shrinks by twice that:
    # 0.06 - 2 * 0.230 / 10 * 0.2955 = 0.0464 rad/s.
    ratio = PIONEER_3DX.wheel_radius / PIONEER_3DX.track
    kv = -strip_model.actuator_biasprm[0, 2]
    assert omega_run == pytest.approx(omega - 2 * PIONEER_FRICTION.scrub_torque() * ratio / kv * ratio, rel=0.03)
    # e from the heading turned so far (the servos need up to 0.1 s to start the turn: at the
    # 10 ms step both wheels begin at the 2 N m torque limit, which turns nothing).
    t = np.linspace(0.0, r.time, 100001)
    e = v_run / omega_run * (1 - np.cos(np.interp(t, r.t, r.yaw - r.yaw[0])))
    assert r.tracking_rms == pytest.approx(np.sqrt(np.mean(e**2)), rel=0.03)
    assert r.tracking_max == pytest.approx(e[-1], rel=0.03)
    assert r.tracking_rms > 1.2 * np.mean(e)


def test_contacts_are_counted_once_per_touch(strip_model):
    # Facing the top wall (nose 14.75 cm from its face) the robot drives at it for 2.5 s at
    # 0.1 m/s (touching after 1.5 s, then pushing), backs off 0.15 m, and does it again, three
    # times: three contact events, not one per control period in contact.
    grid = with_target(STRIP, (0, 4))
    path = path_from_actions(grid, Pose(0, 4, 2), [])
    w = 0.1 / PIONEER_3DX.wheel_radius
    script = [(2.5, w, w), (1.5, -w, -w)] * 3
    r = simulate(grid, path, Scripted(script), model=strip_model, stop_on_collision=False, time_limit=15.0,
                 drive_loop=DriveLoop.ideal())
    assert r.failure.startswith("collision with wall_top")
    assert r.contacts == 3
    pushing = np.count_nonzero(r.x < 0.25 - (0.1475 - 0.002))  # axle within 2 mm of the touching point
    assert pushing > 30  # many control periods in contact, counted as 3


def test_a_path_without_moves_succeeds_at_once(open_model):
    grid = with_target(OPEN, (2, 2))
    path = path_from_actions(grid, Pose(2, 2, 1), [1, 1])  # turns only, on the target
    r = simulate(grid, path, VectorFieldController(), model=open_model)
    assert r.success and r.time == 0.0 and r.steps == 0 and len(r.t) == 1


def _same_run(a, b):
    """Every metric and the whole trajectory equal, to the bit."""
    for name in ("success", "failure", "time", "distance", "effort", "mechanical_energy", "motor_energy",
                 "battery_energy", "tracking_rms", "tracking_max", "contacts", "steps"):
        assert getattr(a, name) == getattr(b, name), name
    assert np.array_equal(a.trajectory, b.trajectory)


@pytest.mark.parametrize("timestep", [None, 0.0025])
def test_one_mujoco_call_per_period_is_the_per_step_run(open_model, timestep):
    # The reversal path ramps (firmware limits) at the start, at the turn and at the stop, so both
    # kinds of period run: held commands (one mj_step call of 5 steps, or 20 at 2.5 ms: two calls
    # of the 10-sample history) and per-step ramps. MuJoCo's physics is the same either way; a
    # wrong history read (an off-by-one in the ring, a lost chunk) changes the energies.
    path = reversal_path()
    runs = [simulate(OPEN_R, path, VectorFieldController(), model=open_model, timestep=timestep, stepping=s)
            for s in ("period", "per_step")]
    assert runs[0].success
    _same_run(*runs)


def test_the_contact_sensor_finds_the_same_collision_as_the_contact_scan():
    poses = np.array([(0, 2, 0), (1, 2, 0), (2, 2, 0), (3, 2, 0), (4, 2, 0)], dtype=np.int64)
    path = Path("manual", Pose(0, 2, 0), np.zeros(4, dtype=np.int8), poses, 0, 0)
    model = compile_scene(WALLED)
    with_sensor = simulate(WALLED, path, VectorFieldController(), model=model)
    import qlmujoco.simulate as sim

    original = sim.CONTACT_SENSOR
    sim.CONTACT_SENSOR = "no such sensor"  # the check falls back to scanning MjData.contact
    try:
        scanned = simulate(WALLED, path, VectorFieldController(), model=model)
    finally:
        sim.CONTACT_SENSOR = original
    assert with_sensor.failure.startswith("collision with shelf_")
    _same_run(with_sensor, scanned)


def test_an_unknown_stepping_is_refused(open_model):
    with pytest.raises(ValueError, match="stepping"):
        simulate(OPEN_L, l_path(), VectorFieldController(), model=open_model, stepping="fast")
