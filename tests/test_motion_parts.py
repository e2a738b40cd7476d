"""The split of a run's energy and time by what the robot did (`energy.motion_parts`)."""

import math

import numpy as np
import pytest

from qlmujoco import Pose, parse_map, path_from_actions
from qlmujoco.batch import PART_FIELDS, simulate_task
from qlmujoco.control import Gains
from qlmujoco.energy import HALF_TRACK, MOTION_PHASES, motion_parts, motion_phase

CRUISE, RAMP, IN_PLACE, CORNER = (MOTION_PHASES.index(p) for p in ("cruise", "ramp", "in_place", "corner"))


def test_motion_phase_by_hand():
    # (v, omega) -> phase at a 0.3 m/s cruise: a spin and a pivot are in place (the inner wheel at
    # or behind rest), a wider arc that yaws is a corner, a straight at >= 95 % of cruise cruises,
    # slower straights (and standing still) are ramps; the yaw threshold 0.25 rad/s is exclusive.
    cases = [((0.0, 1.0), IN_PLACE), ((0.0, -1.0), IN_PLACE), ((HALF_TRACK * 1.0, 1.0), IN_PLACE),
             ((HALF_TRACK * 1.0 + 1e-6, 1.0), CORNER), ((0.2, -1.0), CORNER), ((0.3, 0.0), CRUISE),
             ((0.285, 0.1), CRUISE), ((0.2849, 0.0), RAMP), ((0.0, 0.0), RAMP), ((0.3, 0.25), CRUISE),
             ((0.3, 0.2501), CORNER), ((-0.3, 0.0), CRUISE)]
    v = [c[0][0] for c in cases]
    w = [c[0][1] for c in cases]
    assert motion_phase(v, w, 0.3).tolist() == [c[1] for c in cases]


def test_motion_parts_add_up_and_go_to_the_right_phase():
    # five periods: cruise, cruise, in place, corner, ramp, with energies 1, 2, 4, 8, 16 J
    t = np.array([0.0, 1.0, 2.0, 2.5, 3.0, 4.0, 5.0])
    v = np.array([0.3, 0.3, 0.3, 0.0, 0.25, 0.25, 0.1])
    w = np.array([0.0, 0.0, 0.0, 2.0, 1.0, 0.0, 0.0])
    # period means: (0.3, 0) (0.3, 0) (0.15, 1.0) (0.125, 1.5) (0.25, 0.5) (0.175, 0)
    e = np.array([1.0, 2.0, 4.0, 8.0, 16.0, 32.0])
    parts = motion_parts(t, v, w, e, 0.3, 10.0)
    # (0.15, 1.0): 0.15 <= 0.165: in place; (0.125, 1.5) in place; (0.25, 0.5) corner; (0.175, 0) ramp
    assert parts["cruise_energy_j"] == 3.0 and parts["cruise_time_s"] == 2.0
    assert parts["in_place_energy_j"] == 12.0 and parts["in_place_time_s"] == 1.0
    assert parts["corner_energy_j"] == 16.0 and parts["corner_time_s"] == 1.0
    assert parts["ramp_energy_j"] == 32.0 and parts["ramp_time_s"] == 1.0
    assert parts["turn_energy_j"] == 28.0
    assert parts["electronics_energy_j"] == 50.0
    assert sum(parts[f"{p}_energy_j"] for p in MOTION_PHASES) == e.sum()
    with pytest.raises(ValueError):
        motion_parts(t, v, w, e[:-1], 0.3, 10.0)


def test_a_runs_parts_add_up_to_its_battery_energy_in_mujoco():
    # An L path with a turn in place at the start (facing west, the path goes east): the parts of
    # a simulated run add up to its battery energy, the per-period motor energies to its motor
    # energy, and the in-place and corner parts are both there.
    grid = parse_map("......\n......\n......\n......\n...1..\n", name="open_parts")
    path = path_from_actions(grid, Pose(1, 1, 2), [1, 1, 0, 0, 0, 1, 0, 0])
    gains = Gains(speed=0.4, accel=0.3)
    rec = simulate_task((grid, path, "vector_field", {"controller": {f: getattr(gains, f) for f in gains.__dataclass_fields__}}))
    assert rec["success"], rec["failure"]
    total = rec["electronics_energy_j"] + rec["cruise_energy_j"] + rec["ramp_energy_j"] + rec["turn_energy_j"]
    assert total == pytest.approx(rec["battery_energy_j"], rel=1e-9)
    assert rec["electronics_energy_j"] == pytest.approx(15.0 * rec["time_s"], rel=1e-9)
    times = sum(rec[f"{p}_time_s"] for p in MOTION_PHASES)
    assert times == pytest.approx(rec["time_s"], abs=1e-9)
    assert rec["in_place_energy_j"] > 0 and rec["corner_energy_j"] > 0 and rec["cruise_energy_j"] > 0
    assert rec["in_place_time_s"] > 0.9  # 180 degrees at <= 100 deg/s takes more than 1.8 s, half of it in place
    # the rim-speed integral: at least the straight part's v^2 t, at most the top speed's
    assert 0 < rec["rim_speed_sq_m2_s"] <= 0.4**2 * rec["time_s"] * 1.2
    assert set(PART_FIELDS) <= set(rec)


def test_a_record_without_a_trajectory_has_nan_parts():
    from qlmujoco.batch import failure_record
    rec = failure_record("plan failed: x")
    assert not set(PART_FIELDS) & set(rec)  # the study fills them with NaN (`speed_study.run_all`)
    assert math.isnan(rec["battery_energy_j"])
