"""The firmware drive loop: ramps, latency, yaw-rate cap and pose noise, alone and in MuJoCo."""

import math

import numpy as np
import pytest

from qlmujoco import Pose, parse_map, path_from_actions
from qlmujoco.control import WaypointController
from qlmujoco.drive import MOCAP_NOISE, DriveLoop, DriveLoopState, _ramp
from qlmujoco.robot import PIONEER_3DX
from qlmujoco.scene import compile_scene
from qlmujoco.simulate import simulate

STRIP = parse_map("..........\n..1.......\n..........\n", name="strip")
R = PIONEER_3DX.wheel_radius


class Body:
    """Sends fixed body speeds (v m/s, omega rad/s) as wheel speeds; never finishes."""

    done = False

    def __init__(self, v=0.0, omega=0.0):
        self.cmd = PIONEER_3DX.wheel_speeds(v, omega)
        self.seen = []

    def reset(self, waypoints):
        pass

    def __call__(self, x, y, yaw):
        self.seen.append((x, y, yaw))
        return self.cmd


@pytest.fixture(scope="module")
def strip_model():
    return compile_scene(STRIP)


def still_path():
    return path_from_actions(STRIP, Pose(1, 0, 1), [0, 0])


def test_ramp_limits_speeding_up_and_slowing_down():
    assert _ramp(0.0, 1.0, 0.3, 0.6, 0.05) == pytest.approx(0.015)
    assert _ramp(0.5, 0.0, 0.3, 0.6, 0.05) == pytest.approx(0.47)  # slowing down: decel
    assert _ramp(0.01, -1.0, 0.3, 0.6, 0.05) == pytest.approx(-0.02)  # reversing: decel throughout
    assert _ramp(-0.5, -1.0, 0.3, 0.6, 0.05) == pytest.approx(-0.515)  # speeding up backwards
    assert _ramp(0.0, 0.01, 0.3, 0.6, 0.05) == 0.01  # within one step: exactly there
    assert _ramp(0.0, 1.0, None, 0.6, 0.05) == 1.0


def test_latency_delays_the_command_by_whole_control_periods():
    state = DriveLoopState(DriveLoop(None, None, None, None, None, latency=0.1), control_dt=0.05, substeps=10)
    wheel = PIONEER_3DX.wheel_speeds(0.12, 0.0)
    out = [state.command(*wheel)[-1] for _ in range(4)]
    assert out[0] == out[1] == (0.0, 0.0)
    assert out[2] == pytest.approx(wheel) and out[3] == pytest.approx(wheel)
    assert not state.idle
    for _ in range(2):
        state.command(0.0, 0.0)
    assert not state.idle  # zeros are in the queue but the wheels still get the last command
    state.command(0.0, 0.0)
    assert state.idle


def test_the_ramp_runs_at_every_physics_step():
    state = DriveLoopState(DriveLoop(latency=0.0), control_dt=0.05, substeps=10)
    steps = state.command(*PIONEER_3DX.wheel_speeds(0.12, 0.0))
    v = [PIONEER_3DX.body_speeds(*s)[0] for s in steps]
    np.testing.assert_allclose(v, 0.3 * 0.005 * np.arange(1, 11))  # 0.3 m/s^2 in 5 ms stairs
    assert len(state.command(*PIONEER_3DX.wheel_speeds(state.v, 0.0))) == 1  # held: one pair


def test_bad_drive_loop_parameters_are_refused():
    for bad in (dict(linear_accel=0.0), dict(latency=-0.1), dict(latency=None), dict(yaw_noise=math.inf),
                dict(seed=1.5), dict(max_yaw_rate=-1.0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DriveLoop(**bad)
    with pytest.raises(ValueError, match="drive_loop"):
        simulate(STRIP, still_path(), Body(), drive_loop="fast")


def test_speed_ramps_at_the_firmware_acceleration_after_the_latency(strip_model):
    loop = DriveLoop()
    r = simulate(STRIP, still_path(), Body(0.12), model=strip_model, time_limit=2.0, drive_loop=loop)
    # Ideal ramp after the latency: v(t) = a (t - latency) up to 0.12 m/s at latency + 0.4 s; the
    # velocity servo lags it by about 20 ms, the ramp's 50 ms stairs by half a period.
    t_half = r.t[np.argmax(r.v >= 0.06)]
    assert t_half == pytest.approx(loop.latency + 0.06 / loop.linear_accel, abs=0.06)
    assert r.v[r.t <= loop.latency].max() < 1e-3  # nothing moves before the first command arrives
    assert r.v[-1] == pytest.approx(0.12, rel=0.03)
    # Without the ramp the servo reaches half speed within a few tens of ms.
    fast = simulate(STRIP, still_path(), Body(0.12), model=strip_model, time_limit=2.0, drive_loop=DriveLoop.ideal())
    assert fast.t[np.argmax(fast.v >= 0.06)] < 0.06


def test_turn_rate_ramps_and_the_yaw_rate_is_capped(strip_model):
    loop = DriveLoop(latency=0.0)
    r = simulate(STRIP, still_path(), Body(0.0, 10.0), model=strip_model, time_limit=5.0, drive_loop=loop)
    cap = math.radians(300.0)
    # The rate settles under the cap (0.5 % under: the servos give way to the scrub). At the end
    # of the ramp the measured rate runs up to 2 % ahead of the setpoint at the 10 ms step (0.5 %
    # at 2.5 ms: the soft contacts' creep), so the ceiling on its peak is 3 %.
    assert r.omega.max() < cap * 1.03 and 0.95 * cap < r.omega[-20:].mean() < cap
    # 100 deg/s^2 takes 3 s to reach 300 deg/s.
    t_half = r.t[np.argmax(r.omega >= cap / 2)]
    assert t_half == pytest.approx(0.5 * cap / loop.angular_accel, abs=0.1)


def test_pose_noise_is_seeded_and_has_the_given_spread(strip_model):
    seen = []
    for seed in (3, 3, 4):
        ctl = Body()
        simulate(STRIP, still_path(), ctl, model=strip_model, time_limit=20.0,
                 drive_loop=DriveLoop().with_mocap_noise(seed=seed))
        seen.append(np.array(ctl.seen))
    assert np.array_equal(seen[0], seen[1]) and not np.array_equal(seen[0], seen[2])
    truth = np.array([0.75, 0.25, math.pi / 2])  # standing still at the start cell (row 1, col 0)
    err = seen[0] - truth
    assert err[:, 0].std() == pytest.approx(MOCAP_NOISE[0], rel=0.15)
    assert err[:, 2].std() == pytest.approx(MOCAP_NOISE[1], rel=0.15)
    ctl = Body()
    simulate(STRIP, still_path(), ctl, model=strip_model, time_limit=1.0)
    assert np.abs(np.array(ctl.seen) - truth).max() < 1e-3  # off by default


class StraightToTheEnd(WaypointController):
    """Skips every waypoint but the last: finishes at the end without passing the others."""

    def reset(self, waypoints):
        super().reset(np.asarray(waypoints)[[0, -1]])


def test_success_needs_every_target_not_only_the_last():
    grid = parse_map("......\n......\n......\n.1.2..\n......\n", name="two targets")
    path = path_from_actions(grid, Pose(1, 1, 0), [0, 0, 1, 0, 0])  # via target 1 at (3, 1) to 2
    assert path.success
    model = compile_scene(grid)
    ok = simulate(grid, path, WaypointController(), model=model)
    assert ok.success, ok.failure
    cut = simulate(grid, path, StraightToTheEnd(), model=model)
    assert not cut.success
    assert cut.failure.startswith("control point never within 5 cm of target 1")


def test_ramp_steps_in_closed_form_agree_with_stepping():
    from qlmujoco.drive import _ramp_steps

    rng = np.random.default_rng(0)
    for _ in range(2000):
        current, target = rng.choice([0.0, 1.0]) * rng.normal(scale=0.3), rng.choice([0.0, 1.0]) * rng.normal(scale=0.3)
        accel, decel = rng.choice([None, 0.3]), rng.choice([None, 0.6, 1.7])
        expected, c = [], current
        for _ in range(10):
            c = _ramp(c, target, accel, decel, 0.005)
            expected.append(c)
        np.testing.assert_allclose(_ramp_steps(current, target, accel, decel, 0.005, 10), expected, atol=1e-15)
