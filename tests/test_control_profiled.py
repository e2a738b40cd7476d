"""The profiled law (`Gains.accel`): turns from the firmware's limits whatever the cruise speed, a
trapezoidal speed profile against its closed form, the lookahead following the commanded speed."""

import math

import numpy as np
import pytest

from qlmujoco.control import (LOOKAHEAD, ROT_ACCEL, ROT_VEL_MAX, Gains, VectorFieldController, WaypointController,
                              firmware_corner_speed, heading_gain_limit, simulate_unicycle, trapezoid)
from qlmujoco.robot import PIONEER_3DX

STRAIGHT = np.array([[0.0, 0.0], [6.0, 0.0]])
L_PATH = np.array([[0.25, 0.25], [2.25, 0.25], [2.25, 2.25]])


def body(left, right):
    return PIONEER_3DX.body_speeds(left, right)


@pytest.mark.parametrize("cls", [VectorFieldController, WaypointController])
def test_the_in_place_turn_rate_does_not_depend_on_the_cruise_speed(cls):
    # Facing exactly away from the path the robot turns in place at the firmware's 100 deg/s
    # (braking would allow sqrt(alpha pi) = 2.34 rad/s: the velocity limit binds); 1.67 rad away
    # it turns at sqrt(alpha 1.67) = 1.707 rad/s, the rate from which half the firmware's
    # deceleration stops it in time. Neither depends on the cruise speed.
    for v in (0.12, 0.3, 0.6, 1.0):
        ctl = cls(speed=v, accel=0.3)
        assert ctl.turn_rate == ROT_VEL_MAX
        ctl.reset(STRAIGHT)
        lin, omega = body(*ctl(0.0, 0.0, math.pi))
        assert lin == pytest.approx(0.0, abs=1e-12)
        assert abs(omega) == pytest.approx(math.radians(100.0), rel=1e-9)
        if cls is WaypointController:  # F straight at the waypoint (6, 0) from the control point
            yaw = 1.67
            cx, cy = LOOKAHEAD * math.cos(yaw), LOOKAHEAD * math.sin(yaw)
            fx, fy = 6.0 - cx, -cy
            error = abs(math.atan2(-math.sin(yaw) * fx + math.cos(yaw) * fy, math.cos(yaw) * fx + math.sin(yaw) * fy))
            assert math.pi / 2 < error < math.pi / 2 + 0.2
            ctl.reset(STRAIGHT)
            lin, omega = body(*ctl(0.0, 0.0, yaw))
            assert lin == pytest.approx(0.0, abs=1e-12)
            assert abs(omega) == pytest.approx(math.sqrt(ROT_ACCEL * error), rel=1e-9)
            assert abs(omega) < ROT_VEL_MAX
    # the dissertation's law turns at speed / lookahead: 6 rad/s asked at 0.6 m/s
    assert VectorFieldController(speed=0.6).turn_rate == pytest.approx(6.0)


def test_an_in_place_start_takes_the_same_time_at_every_cruise_speed():
    # Kinematic runs (no firmware): from facing away, the time until the robot first moves
    # forward is the same at every cruise speed.
    first_move = []
    for v in (0.2, 0.6, 1.0):
        traj = simulate_unicycle(WaypointController(speed=v, accel=0.3), STRAIGHT, (0.0, 0.0, math.pi))
        moved = np.hypot(np.diff(traj[:, 1]), np.diff(traj[:, 2])) > 1e-9
        first_move.append(traj[1 + int(np.argmax(moved)), 0])
    assert max(first_move) - min(first_move) < 1e-9
    # In place for the first 90 degrees (then the exact law turns on the move) at 100 deg/s:
    # (pi / 2) / 1.745 rad/s = 0.90 s, to a few control periods.
    assert math.pi / 2 / ROT_VEL_MAX <= first_move[0] < math.pi / 2 / ROT_VEL_MAX + 0.1


@pytest.mark.parametrize("cls", [VectorFieldController, WaypointController])
def test_corner_speed_and_yaw_cap_come_from_the_firmware(cls):
    # The corner speed is the firmware's yaw rate x the 10 cm lookahead, at any cruise speed, and
    # no command yaws faster than the firmware's 100 deg/s on an L path driven at 1 m/s.
    assert firmware_corner_speed() == pytest.approx(math.radians(100.0) * 0.10)
    for v in (0.3, 1.0):
        assert cls(speed=v, accel=0.3).corner_speed == pytest.approx(firmware_corner_speed())
    ctl = cls(speed=1.0, accel=0.3)
    traj = simulate_unicycle(ctl, L_PATH, (0.25, 0.25, 0.0), control_dt=0.05)  # the period the ramp assumes
    assert ctl.done
    yaw_rate = np.diff(traj[:, 3]) / np.diff(traj[:, 0])
    assert np.abs(yaw_rate).max() <= ROT_VEL_MAX * (1 + 1e-9)
    speed = np.hypot(np.diff(traj[:, 1]), np.diff(traj[:, 2])) / np.diff(traj[:, 0])
    # a triangle along the 2 m legs: its peak is the closed form's for the control point's 1.9 m
    peak = trapezoid(1.9, firmware_corner_speed(), 1.0, firmware_corner_speed(), 0.3, 0.3)["peak"]
    assert peak - 0.05 < speed.max() <= peak + 0.02
    # ... and is down to the corner speed (or below it, turning) near the corner
    near = np.hypot(traj[1:, 1] - 2.25, traj[1:, 2] - 0.25) < 0.3
    assert speed[near].min() <= 1.001 * firmware_corner_speed() and speed[near].max() < 0.6


def test_trapezoid_closed_form_by_hand():
    # 0 -> 1 m/s at 0.5 m/s^2 takes 2 s and 1 m, so does the stop: 3 m is 1 m of cruise at 1 m/s.
    t = trapezoid(3.0, 0.0, 1.0, 0.0, 0.5, 0.5)
    assert (t["ramp_up_s"], t["ramp_up_m"], t["cruise_s"], t["cruise_m"], t["ramp_down_s"], t["ramp_down_m"]) == \
        pytest.approx((2.0, 1.0, 1.0, 1.0, 2.0, 1.0))
    assert t["time_s"] == pytest.approx(5.0) and t["peak"] == 1.0
    # 1 m is too short: a triangle peaking where v^2 / (2 a) + v^2 / (2 a) = 1, v = sqrt(0.5)
    t = trapezoid(1.0, 0.0, 1.0, 0.0, 0.5, 0.5)
    assert t["peak"] == pytest.approx(math.sqrt(0.5)) and t["cruise_m"] == 0.0
    assert t["time_s"] == pytest.approx(2 * math.sqrt(0.5) / 0.5)
    # unequal limits and end speeds: the parts add up to the distance, each part its own formula
    t = trapezoid(2.0, 0.2, 0.8, 0.1, 0.3, 0.6)
    assert t["ramp_up_m"] == pytest.approx((0.8**2 - 0.2**2) / 0.6)
    assert t["ramp_down_m"] == pytest.approx((0.8**2 - 0.1**2) / 1.2)
    assert t["ramp_up_m"] + t["cruise_m"] + t["ramp_down_m"] == pytest.approx(2.0)
    assert t["ramp_up_s"] == pytest.approx(2.0) and t["ramp_down_s"] == pytest.approx(0.7 / 0.6)
    with pytest.raises(ValueError):
        trapezoid(1.0, 0.0, 1.0, 0.0, 0.0, 0.5)


def test_the_controller_ramps_as_the_closed_form_says():
    # A 6 m straight, kinematic, cruise 1 m/s at 0.5 m/s^2 from the corner speed (the floor of the
    # profile): the ramp to cruise takes (1 - v_c) / a s and (1 - v_c^2) / (2 a) m, to one
    # control period.
    a, top, dt = 0.5, 1.0, 0.05
    ctl = WaypointController(speed=top, accel=a)
    traj = simulate_unicycle(ctl, STRAIGHT, (0.0, 0.0, 0.0), control_dt=dt)
    speed = np.diff(traj[:, 1]) / dt
    reached = int(np.argmax(speed >= top - 1e-9))
    v_c = firmware_corner_speed()
    closed = trapezoid(6.0, v_c, top, v_c, a, a)
    assert traj[reached, 0] == pytest.approx(closed["ramp_up_s"], abs=1.01 * dt)  # the start of the first period at top
    assert traj[reached, 1] == pytest.approx(closed["ramp_up_m"], abs=top * dt)
    # cruising, the lookahead is v / g; at the start it was the dissertation's 10 cm
    assert WaypointController(speed=top, accel=a).current_lookahead == LOOKAHEAD
    ctl.reset(STRAIGHT)
    for x in np.arange(0.0, 3.0, top * dt):
        ctl(x, 0.0, 0.0)
    assert ctl.current_lookahead == pytest.approx(top / heading_gain_limit())
    # the profile slows for the end: the last metre is slower than cruise
    end = traj[:, 1] > 5.3
    assert speed[end[1:]].max() < 0.7 * top


def test_gains_carry_the_profiled_law_and_refuse_a_bad_acceleration():
    assert Gains().accel is None and Gains().controller("waypoint").accel is None  # the dissertation's law
    assert Gains(speed=0.6, accel=0.5).controller("vector_field").accel == 0.5
    for bad in (0.0, -0.3, math.nan, True):
        with pytest.raises(ValueError):
            Gains(accel=bad)
