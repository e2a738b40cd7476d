"""The speed study: its gain rule, a faster run against hand values, and a tiny study end to end."""

import json
import math

import pytest

from qlmujoco import Pose, parse_map, path_from_actions
from qlmujoco.control import K_F, LOOKAHEAD
from qlmujoco.drive import PIONEER_DRIVE_LOOP
from qlmujoco.energy import PIONEER_DRIVE_TRAIN
from qlmujoco.scene import compile_scene
from qlmujoco.simulate import simulate
from qlmujoco.studies import speed_study as ss

OPEN = parse_map("......\n......\n......\n......\n...1..\n", name="open_speed")


def test_the_gain_rule_by_hand():
    # The heading-gain limit: 0.2 rad of heading error at gain g needs 0.2 g^2 of yaw
    # acceleration; the firmware gives 100 deg/s^2 = 1.745 rad/s^2: g = 2.954 /s.
    assert ss.heading_gain_limit() == pytest.approx(math.sqrt(math.radians(100.0) / 0.2), rel=1e-12)
    slow = ss.gains_for("vector_field", 0.12)
    assert (slow.lookahead, slow.k_f, slow.corner_speed) == (LOOKAHEAD, K_F, None)  # the dissertation's
    fast = ss.gains_for("vector_field", 1.0)
    assert fast.lookahead == pytest.approx(1.0 / 2.954, rel=1e-3)
    # k_f keeps k_f * lookahead = 2 (as at the dissertation's tuning) and the 45-degree margin
    # against the 0.1 s latency: pi^2 / (8 * 1.0 * 0.1) = 12.3 /m; the first binds, 5.9 /m.
    assert fast.k_f == pytest.approx(min(K_F * LOOKAHEAD / fast.lookahead, math.pi**2 / 0.8), rel=1e-12)
    assert fast.k_f == pytest.approx(5.908, rel=1e-3)
    assert fast.corner_speed == ss.BASELINE_SPEED
    assert ss.gains_for("waypoint", 0.6).k_f == K_F  # unused by the waypoint law
    # The clearance: half a 0.5 m cell less half the 0.381 m robot.
    assert ss.clearance(0.5) == pytest.approx(0.25 - 0.1905)


def test_a_faster_run_needs_less_electronics_energy_and_tracks_no_better():
    # The same L-shaped path at 0.12 and at 0.45 m/s with the study's gains. The electronics draw
    # 15 W for as long as the run lasts: battery - motor energy is that, to the joule, and the
    # faster run's is smaller. Its tracking error is not smaller: the corner cut grows with the
    # lookahead (0.48 d: 4.8 cm at d = 0.10 m, 7.3 cm at 0.152 m).
    grid = OPEN
    path = path_from_actions(grid, Pose(1, 1, 0), [0, 0, 0, 1, 0, 0])  # 3 cells along +x, left, 2 along +y
    model = compile_scene(grid)
    runs = {v: simulate(grid, path, ss.gains_for("vector_field", v).controller("vector_field"), model=model)
            for v in (0.12, 0.45)}
    for r in runs.values():
        assert r.success, r.failure
        electronics = r.battery_energy - r.motor_energy
        assert electronics == pytest.approx(PIONEER_DRIVE_TRAIN.electronics_power * r.time, abs=1e-6)
    slow, fast = runs[0.12], runs[0.45]
    assert fast.battery_energy - fast.motor_energy < slow.battery_energy - slow.motor_energy
    assert fast.tracking_max >= slow.tracking_max and fast.tracking_rms >= slow.tracking_rms
    assert fast.tracking_max == pytest.approx(0.48 * ss.gains_for("vector_field", 0.45).lookahead, abs=0.015)


def test_a_straight_run_saves_the_electronics_time_of_the_speed():
    # 2 m straight at 0.12 and 0.3 m/s: the start-up, the latency and the stop cost about the same
    # time at both speeds (the firmware ramps for v / a: 0.4 s against 1 s), so the electronics
    # energy saved is the draw times the cruising time saved, 15 W x d (1/0.12 - 1/0.3), within 10 %.
    grid = parse_map("......\n.....1\n", name="strip_speed")
    path = path_from_actions(grid, Pose(1, 1, 1), [0, 0, 0, 0])
    model = compile_scene(grid)
    runs = {v: simulate(grid, path, ss.gains_for("vector_field", v).controller("vector_field"), model=model)
            for v in (0.12, 0.3)}
    saved = (runs[0.12].battery_energy - runs[0.12].motor_energy) - (runs[0.3].battery_energy - runs[0.3].motor_energy)
    distance = runs[0.12].distance
    hand = PIONEER_DRIVE_TRAIN.electronics_power * distance * (1 / 0.12 - 1 / 0.3)
    assert saved == pytest.approx(hand, rel=0.10)
    assert runs[0.3].time < runs[0.12].time - 0.5 * distance * (1 / 0.12 - 1 / 0.3)
    assert PIONEER_DRIVE_LOOP.linear_accel == 0.3  # the ramp the estimate assumes


TINY_MAP = "name: tiny_speed\ncell_size: 0.5\n1....\n.##..\n....2\n"


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("speed")
    (root / "tiny_speed.txt").write_text(TINY_MAP)
    saved = ss.TOUR_MAP, ss.POWER_SPEEDS
    ss.TOUR_MAP, ss.POWER_SPEEDS = str(root / "tiny_speed.txt"), (0.3, 0.6)  # the physics checks, tiny too
    try:
        argv = ["--maps", str(root / "tiny_speed.txt"), "--starts", "2", "--speeds", "0.3", "--controllers",
                "vector_field", "waypoint", "--jobs", "1", "--out", str(root / "results" / "speed_study")]
        summary = ss.main(argv)
    finally:
        ss.TOUR_MAP, ss.POWER_SPEEDS = saved
    return root, argv, summary


def test_tiny_speed_study_writes_every_field(tiny_study):
    root, _, summary = tiny_study
    out = root / "results" / "speed_study"
    for name in ("runs.jsonl", "physics.jsonl", "runs.csv", "summary.json", "energy_vs_speed.png",
                 "energy_vs_tracking.png", "power_curve.png"):
        assert (out / name).is_file(), name
    disk = json.loads((out / "summary.json").read_text())
    for key in ("records", "best", "power_curve", "pareto", "turn_cell", "ranking", "electronics", "physics", "meta"):
        assert key in disk, key
    # 0.12 m/s is always run; 2 starts x 5 planners per map, controller and speed.
    assert disk["meta"]["speeds"] == [0.12, 0.3]
    assert len(disk["records"]) == 2 * 2
    for r in disk["records"]:
        assert set(ss.RECORD_FIELDS) <= set(r)
        assert r["runs"] == 2 * len(ss.PLANNERS)
        if r["success_rate"] > 0:
            # battery = motors + 15 W x time, for the means over the same successful runs
            assert r["battery_energy_j"] == pytest.approx(r["motor_energy_j"] + 15.0 * r["time_s"], rel=1e-9)
            assert r["motor_energy_j"] > r["mechanical_energy_j"] > 0
    assert {(b["map"], b["controller"]) for b in disk["best"]} == {("tiny_speed", "vector_field"), ("tiny_speed", "waypoint")}
    for b in disk["best"]:
        assert {"speed_m_s", "battery_energy_j", "baseline_speed_m_s", "baseline_battery_energy_j"} <= set(b)
        assert b["baseline_speed_m_s"] == 0.12
        if b["feasible"]:
            assert b["battery_energy_j"] <= b["baseline_battery_energy_j"] or not b["baseline_feasible"]
    assert [p["speed_m_s"] for p in disk["power_curve"]] == [0.3, 0.6]
    for p in disk["power_curve"]:
        assert set(p) >= {"speed_m_s", "motion_power_w", "published_w"}
        assert p["published_w"] == pytest.approx(0.29 + 7.4 * p["speed_m_s"])
    assert {e["electronics_factor"] for e in disk["electronics"]} == {0.5, 2.0}
    assert len(disk["physics"]["timestep"]) == 2 * 2  # each controller at 0.12 and 0.3 m/s
    assert len(disk["physics"]["heading_gain"]) == 2 * 3  # each controller at 0.3 m/s, gain x0.5, 1, 2


def test_tiny_speed_study_resumes_without_simulating(tiny_study, capsys):
    root, argv, summary = tiny_study
    saved = ss.TOUR_MAP, ss.POWER_SPEEDS
    ss.TOUR_MAP, ss.POWER_SPEEDS = str(root / "tiny_speed.txt"), (0.3, 0.6)
    try:
        again = ss.main(argv + ["--resume"])
    finally:
        ss.TOUR_MAP, ss.POWER_SPEEDS = saved
    assert again["meta"]["simulations_driven"] == 0
    assert again["records"] == summary["records"]


def test_bad_speeds_are_refused(capsys):
    for bad in ("0", "-0.1", "1.5", "fast"):
        with pytest.raises(SystemExit) as exc:
            ss.parse_args(["--speeds", bad])
        assert exc.value.code == 2
        assert "--speeds" in capsys.readouterr().err
