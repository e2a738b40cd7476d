"""The speed study: its gains, a faster run against hand values, its answers and checks on hand-made
records, its option errors, and a tiny study end to end."""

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


def test_the_gains_are_the_profiled_law_at_every_speed():
    # One law at every speed: the dissertation's 10 cm lookahead and k_f 20 as the base, retuned
    # to the commanded speed; the turns from the firmware, not from the cruise speed.
    for v in (0.12, 0.6, 1.0):
        g = ss.gains_for("vector_field", v, 0.5)
        assert (g.lookahead, g.k_f, g.accel, g.corner_speed, g.turn_rate) == (LOOKAHEAD, K_F, 0.5, None, None)
        assert g.controller("waypoint").turn_rate == ss.ROT_VEL_MAX
    # cruising at 1 m/s: lookahead v / 2.954 /s = 0.3385 m; k_f the least of 20 x 0.10 / 0.3385 = 5.91,
    # 20 x 0.12 / 1.0 = 2.4 and pi^2 / (8 x 1.0 x 0.1) = 12.3: 2.4 /m
    d, k_f = ss.cruise_gains(1.0)
    assert d == pytest.approx(1.0 / math.sqrt(math.radians(100.0) / 0.2), rel=1e-12)
    assert k_f == pytest.approx(2.4, rel=1e-12)
    assert ss.cruise_gains(0.12) == (LOOKAHEAD, K_F)
    # The clearance: half a 0.5 m cell less half the 0.381 m robot.
    assert ss.clearance(0.5) == pytest.approx(0.25 - 0.1905)
    with pytest.raises(ValueError):
        ss.gains_for("unicycle", 0.3)


def test_a_faster_run_needs_less_electronics_energy_and_tracks_as_well():
    # The same L-shaped path at 0.12 and at 0.45 m/s with the study's gains. The electronics draw
    # 15 W for as long as the run lasts: battery - motor energy is that, to the joule, and the
    # faster run's is smaller. The corners are driven at the same corner speed and lookahead, so
    # the faster run's tracking max stays within the dissertation's corner cut (0.48 x 10 cm) + 1 cm.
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
    assert fast.tracking_max <= 0.48 * LOOKAHEAD + 0.01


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
    for key in ("records", "least_energy", "best", "drag", "power_curve", "pareto", "turn_cell", "ranking",
                "electronics", "physics", "meta"):
        assert key in disk, key
    # 0.12 m/s is always run; 2 starts x 5 planners per map, controller and speed; one record per
    # electronics draw (7.5, 15, 30 W) at the one acceleration
    assert disk["meta"]["speeds"] == [0.12, 0.3]
    assert disk["meta"]["electronics_w"] == [7.5, 15.0, 30.0]
    assert len(disk["records"]) == 2 * 2 * 3
    for r in disk["records"]:
        assert set(ss.RECORD_FIELDS) <= set(r)
        assert r["runs"] == 2 * len(ss.PLANNERS) and r["acceleration_m_s2"] == 0.3
        if r["success_rate"] > 0:
            # battery = motors + draw x time, for the means over the same successful runs, and its parts add up
            assert r["battery_energy_j"] == pytest.approx(r["motor_energy_j"] + r["electronics_w"] * r["time_s"], rel=1e-9)
            parts = sum(r[k] for k in ss.PART_ENERGIES)
            assert parts == pytest.approx(r["battery_energy_j"], rel=1e-9)
            assert r["turn_energy_j"] == pytest.approx(r["in_place_energy_j"] + r["corner_energy_j"], rel=1e-9)
            assert sum(r[k] for k in ss.PART_TIMES) == pytest.approx(r["time_s"], rel=1e-9)
            assert r["motor_energy_j"] > r["mechanical_energy_j"] > 0
        assert r["success_low"] <= r["success_rate"] <= r["success_high"]
    assert {(b["map"], b["controller"]) for b in disk["best"]} == {("tiny_speed", "vector_field"), ("tiny_speed", "waypoint")}
    for b in disk["best"]:
        assert b["baseline_speed_m_s"] == 0.12 and "tracking max <" in b["limit"]
        if b["saving"] is not None:  # quoted only where both speeds meet the limit
            assert b["feasible"] and b["baseline_feasible"]
    assert len(disk["least_energy"]) == 2 * 3 and len(disk["drag"]) == 2 * 2
    for b in disk["least_energy"]:
        assert b["determined"] and b["speed_m_s"] in (0.12, 0.3)
    assert [p["speed_m_s"] for p in disk["power_curve"]] == [0.3, 0.6]
    for p in disk["power_curve"]:
        assert set(p) >= {"speed_m_s", "motion_power_w", "published_w"}
        assert p["published_w"] == pytest.approx(0.29 + 7.4 * p["speed_m_s"])
    assert len(disk["physics"]["timestep"]) == 2 * 2  # each controller at 0.12 and 0.3 m/s
    header = (out / "runs.csv").read_text().splitlines()[0].split(",")
    assert "timed_out" in header and "ramp_energy_j" in header
    assert len(header) == len(set(header))  # no column twice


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


def test_bad_speeds_are_refused_in_one_line_before_out_exists(tmp_path, capsys):
    # 0.0000004 m/s is positive but rounds to 0 in the firmware's whole mm/s; 1.2 m/s is past the
    # wheels' 12.3 rad/s x 0.0975 m = 1.199 m/s. Each: one line naming the option, exit 2, and
    # --out never created.
    out = tmp_path / "never"
    for option, bad in (("--speeds", "0.0000004"), ("--speeds", "0"), ("--speeds", "-0.1"), ("--speeds", "1.2"),
                        ("--speeds", "fast"), ("--speeds", "nan"), ("--accelerations", "0"),
                        ("--accelerations", "2.5"), ("--electronics-w", "-1")):
        with pytest.raises(SystemExit) as exc:
            ss.main([option, bad, "--out", str(out)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert option in err and len(err.strip().splitlines()) == 1, err
        assert not out.exists()
    assert ss.MAX_SPEED == 1.199  # floor(12.3 x 0.0975 m/s to whole mm/s)
    with pytest.raises(SystemExit):
        ss.parse_args(["--speeds", "1.3"])
    assert "to 1.199 m/s" in capsys.readouterr().err
    assert ss.parse_args(["--speeds", "1.199", "0.0104"]).speeds == [0.01, 0.12, 1.199]


def test_a_degenerate_fit_is_not_determined():
    from qlmujoco.fits import fit_linear

    def fit(lengths, turns, energy):
        return ss.fit_verdict(fit_linear({"a": lengths, "b": turns}, energy))

    # fewer points than parameters (3): two runs
    assert "points" in fit([1.0, 2.0], [1, 2], [10.0, 20.0])
    # a negative energy per metre (the README's tiny run had -1.67 J/m)
    assert "not positive" in fit([1.0, 2.0, 3.0, 4.0, 5.0], [0, 2, 1, 3, 2], [50.0, 60.0, 40.0, 50.0, 30.0])
    # an exact plane through 4 points: no residual, an interval of zero width
    lengths, turns = [1.0, 2.0, 3.0, 4.0], [0, 1, 0, 2]
    assert fit(lengths, turns, [5 * a + 12 * b + 3 for a, b in zip(lengths, turns)]) == "zero-width interval"
    # with noise it is determined
    noisy = [5 * a + 12 * b + 3 + e for a, b, e in zip(lengths + [5.0], turns + [1], [0.1, -0.2, 0.15, -0.05, 0.1])]
    assert fit(lengths + [5.0], turns + [1], noisy) is None


def test_the_time_step_check_refuses_timed_out_or_failed_pairs():
    def tour(time_s, success=True, failure=""):
        return {"controller": "waypoint", "speed_m_s": 1.0, "success": success, "failure": failure,
                "timed_out": "time limit" in failure, "time_s": time_s, "effort_rad": 10.0,
                "mechanical_energy_j": 5.0, "motor_energy_j": 20.0, "battery_energy_j": 100.0, "tracking_max_m": 0.05}

    out = ss.timestep_check(tour(255.0, False, "time limit 255.0 s reached"), tour(255.0, False, "time limit 255.0 s reached"))
    assert not out["compared"] and "time limit" in out["refused"] and math.isnan(out["largest_difference"])
    out = ss.timestep_check(tour(50.0), tour(60.0, False, "collision with shelf_1"))
    assert not out["compared"] and "collision" in out["refused"]
    out = ss.timestep_check(tour(50.0), tour(40.0))
    assert out["compared"] and out["largest_difference"] == pytest.approx(0.25) and out["largest_in"] == "time_s"
    assert "not compared" in ss.format_physics([ss.timestep_check(tour(1.0, False, "time limit"), tour(1.0))])


def test_least_energy_skips_failed_speeds_and_savings_need_both_within_the_limit():
    def rec(v, battery, success=1.0, track=0.03):
        return {"map": "m", "controller": "waypoint", "acceleration_m_s2": 0.3, "electronics_w": 15.0, "speed_m_s": v,
                "battery_energy_j": battery, "rim_speed_sq_m2_s": 10.0 * v, "success_rate": success,
                "shelf_contacts": 0, "tracking_max_m": track}

    records = [rec(0.12, 2000.0, track=0.062), rec(0.3, 1200.0), rec(0.6, 900.0, success=0.9), rec(1.0, 1000.0)]
    (least,) = ss.least_energy(records)
    assert least["speed_m_s"] == 1.0 and least["at_top"] and least["failed_speeds_m_s"] == [0.6]
    assert least["saving"] == pytest.approx(0.5)
    (heavy,) = ss.least_energy(records, viscous=50.0)  # + 50 x 10 v: 0.3 -> 1350, 1.0 -> 1500
    assert heavy["speed_m_s"] == 0.3 and not heavy["at_top"]

    class Study:
        maps = {"m": type("M", (), {"cell_size": 0.5})()}
    (best,) = ss.best_speeds(records, Study())
    assert best["speed_m_s"] == 1.0 and best["binds_at_m_s"] == [0.12]
    assert not best["baseline_feasible"] and math.isnan(best["saving"])  # 0.12 misses the 5.95 cm limit


def test_the_wilson_interval_by_hand():
    # 8 of 10: p = 0.8, z = 1.96: centre (0.8 + 0.1921) / 1.3841 = 0.7168, half 0.2265
    low, high = ss.wilson(8, 10)
    assert (low, high) == pytest.approx((0.4902, 0.9433), abs=2e-4)
    assert ss.wilson(10, 10)[1] == 1.0 and ss.wilson(0, 10)[0] == 0.0
    assert ss.wilson(10, 10)[0] == pytest.approx(0.7225, abs=2e-4)
