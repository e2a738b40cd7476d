"""The warehouse study: bad input refused in one line before any work; a tiny run end to end."""

import json

import pytest

from qlmujoco.studies import commands
from qlmujoco.studies.warehouse_study import aggregate, mean_interval, saturation, wilson
from qlmujoco.warehouse.league import write_league
from qlmujoco.warehouse.problems import load_problem
from warehouse_helpers import study_refused


def test_bad_input_is_one_line_exit_2_before_any_work(tmp_path, capsys):
    out = tmp_path / "out"
    path = write_league(load_problem("warehouse_small_10"), tmp_path / "p", "x")
    data = json.loads(path.read_text())
    del data["taskFile"]
    missing = tmp_path / "p" / "missing.json"
    missing.write_text(json.dumps(data))
    (tmp_path / "p" / "agents" / "blocked.agents").write_text("1\n0\n")
    blocked = tmp_path / "p" / "blocked.json"
    blocked.write_text(json.dumps({**json.loads(path.read_text()), "agentFile": "agents/blocked.agents", "teamSize": 1}))
    cases = [
        (["--steps", "0"], "--steps must be at least 1, got 0"),
        (["--problem", str(missing)], "missing.json: taskFile: missing"),
        (["--problem", str(blocked)], "blocked.json: agentFile: "),
        (["--problem", str(path), "--robots", "11"], "--robots 11: " + str(path) + ": agentFile: asked for 11 robots, it holds 10 starts"),
        (["--problem", "nowhere"], "--problem nowhere: not a file nor a known problem"),
        (["--methods", "astar"], "--methods: 'astar' is not one of"),
        (["--problem", "warehouse_small_10", "--robots", "5", "--methods", "cbs"], "--methods cbs: plans grid4 moves only"),
        (["--problem", "library", "--robots", "5", "--action-model", "rotation"], "the rotation model needs headings"),
    ]
    for argv, says in cases:
        study_refused(capsys, argv + ["--out", str(out)], says)
    assert not out.exists()


def test_intervals_by_hand():
    m = mean_interval([1.0, 2.0, 3.0])  # sd 1, t(0.975, 2) = 4.3027: half width 4.3027 / sqrt(3)
    assert m["mean"] == 2.0 and m["high"] - 2.0 == pytest.approx(4.3027 / 3 ** 0.5, rel=1e-3)
    w = wilson(5, 10)
    assert (w["low"], w["high"]) == pytest.approx((0.2366, 0.7634), abs=1e-4)


def test_saturation_and_failed_runs_count_zero():
    recs = [{"problem": "p", "action_model": "grid4", "method": "m", "robots": n, "seed": s, "steps": 10,
             "throughput": tp, "valid": ok, "upper_bound": 10, "plan_ms_median": 1.0, "plan_ms_p99": 2.0,
             "waits_per_task": 0.0, "timeouts": 0, "livelocks": 0}
            for n, s, tp, ok in [(1, 0, 0.1, True), (1, 1, 0.1, True), (2, 0, 0.2, True), (2, 1, 0.2, True),
                                 (4, 0, 0.4, True), (4, 1, 0.9, False)]]
    agg = aggregate(recs)
    at4 = next(a for a in agg if a["robots"] == 4)
    assert at4["throughput_all_runs"]["mean"] == pytest.approx(0.2)  # the failed run counts 0, not 0.9
    assert at4["throughput_valid_runs"]["mean"] == pytest.approx(0.4) and at4["valid"]["rate"] == 0.5
    s = saturation(agg)[0]
    assert s["saturates_at"] == 2 and s["peak_robots"] == 2  # 0.2 -> 0.2 adds nothing


def test_a_tiny_study_end_to_end_and_resumed(tmp_path, capsys):
    out = tmp_path / "out"
    argv = ["--problem", "wh_12x14_s0", "--action-model", "grid4", "--robots", "1", "3", "--methods", "prioritized",
            "--steps", "25", "--seeds", "2", "--jobs", "1", "--out", str(out)]
    summary = commands.run("warehouse_study", argv) or json.loads((out / "summary.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["study"] == "warehouse_study" and len(summary["records"]) == 4
    for r in summary["records"]:
        assert r["valid"] and 0 <= r["tasks_finished"] <= r["upper_bound"] and r["steps"] == 25
    one = [r for r in summary["records"] if r["robots"] == 1]
    assert all(r["tasks_finished"] == one[0]["tasks_finished"] for r in one)  # a deterministic planner
    assert {p.name for p in out.glob("*.png")} == {"throughput.png", "plan_time.png", "congestion.png"}
    capsys.readouterr()
    commands.run("warehouse_study", argv + ["--resume"])
    assert "4 runs on disk" in capsys.readouterr().err
