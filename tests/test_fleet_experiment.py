"""experiments.library_multiagent: its records and statistics, --seeds, the command line, Ctrl-C."""

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet.executor import FleetRun
from qlmujoco.fleet.tasks import CARRY, DONE
from qlmujoco.studies import library_multiagent_jobs as lmj
from qlmujoco.studies import library_multiagent_methods as lmm
from qlmujoco.studies import library_multiagent_records as lmr

REPO = Path(__file__).resolve().parents[1]
SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


def hand_run(steps, done, success) -> FleetRun:
    """A two-robot FleetRun with the given steps per robot; ``done[i]`` False leaves robot i
    unfinished (carrying) at the end."""
    stages = np.array([[CARRY, CARRY], [DONE if d else CARRY for d in done]])
    return FleetRun(success=success, failure="" if success else "step cap: not finished within 500 steps",
                    steps_per_robot=np.array(steps), total_steps=int(sum(steps)), positions=np.zeros((2, 2), int),
                    books_delivered=0, stages=stages)


def test_steps_over_all_runs_count_an_unfinished_robot_at_the_cap():
    runs = [hand_run([100, 120], [True, True], True),
            hand_run([80, 500], [True, False], False),  # step cap: robot 1 never finished
            hand_run([40, 37], [True, False], False)]  # a collision at step 37: robot 1 counted at the cap too
    rec = lmj._runs_record(runs, 500)
    assert rec["steps_per_robot_all"] == [110.0, 290.0, 270.0]
    assert rec["total_steps_all"] == [220.0, 580.0, 540.0]
    assert rec["steps_per_robot"] == [110.0, 290.0, 38.5]  # as counted: the failed runs' own steps
    out = lmr.fleet_record("ql_cl_tl", 2, 0, {k: v * 4 for k, v in rec.items()})  # 12 runs, 4 successful
    assert out["success_rate"] == pytest.approx(4 / 12) and out["successful_runs"] == 4
    assert out["steps_per_robot_all_runs"] == pytest.approx((110 + 290 + 270) / 3)
    assert math.isnan(out["steps_per_robot"])  # fewer than MIN_SUCCESSFUL_RUNS succeeded: no mean of them
    many = lmr.fleet_record("ql_cl_tl", 2, 0, {k: v * 10 for k, v in rec.items()})
    assert many["steps_per_robot"] == pytest.approx(110) and many["total_steps"] == pytest.approx(220)
    assert many["failures"] == {"step cap": 20}


def test_one_successful_run_of_a_hundred_gives_no_mean():
    runs = {"success": [True] + [False] * 99, "steps_per_robot": [200.0] * 100, "steps_per_robot_all": [500.0] * 100,
            "total_steps": [200.0] * 100, "total_steps_all": [500.0] * 100, "makespan": [1.0] * 100,
            "failure": [""] + ["step cap"] * 99}
    rec = lmr.fleet_record("ql_plain_13950", 1, 0, runs)
    assert math.isnan(rec["steps_per_robot"]) and rec["steps_per_robot_all_runs"] == 500.0


def synthetic(sizes, seed=0):
    """Records in which E_i peaks at 5 robots."""
    out = []
    for n in sizes:
        spr = 240.0 / n ** 0.8
        out.append({"method": "ql_cl_tl", "robots": n, "seed": seed, "success_rate": 1.0 - 0.01 * n,
                    "steps_per_robot": spr, "total_steps": spr * n * (1 + 0.02 * (n - 5) ** 2)})
    return out


def test_efficiency_normalisation_does_not_depend_on_the_sizes_run():
    full, more, few = synthetic(range(1, 10)), synthetic(list(range(1, 10)) + [12, 16]), synthetic([1, 2, 3])
    for recs in (full, more, few):
        lmr.add_efficiency(recs)
    by = lambda recs: {r["robots"]: r["efficiency_normalized"] for r in recs}  # noqa: E731
    assert by(full) == {n: by(more)[n] for n in range(1, 10)}  # 12 and 16 robots do not move the scale
    assert max(by(full).values()) == pytest.approx(1.0)
    assert all(math.isnan(v) for v in by(few).values())  # not 1.00 at 3 robots: no number without 1..9
    gap = synthetic(range(1, 10))
    gap[6]["steps_per_robot"] = gap[6]["total_steps"] = float("nan")  # 7 robots: too few successful runs
    lmr.add_efficiency(gap)
    assert all(math.isnan(r["efficiency_normalized"]) for r in gap)  # no maximum over the other eight
    # eq. 3.7 by hand for one row: S R / N with R = steps alone / steps with i robots
    r2 = next(r for r in full if r["robots"] == 2)
    assert r2["efficiency"] == pytest.approx(0.98 * (240.0 / (240 / 2 ** 0.8)) / r2["total_steps"])
    # Table 8 through eq. 3.7, by hand: 9 robots: 0.94 * (236.08 / 48.72) / 438.48, over the maximum (8 robots)
    pub = lmr.published_efficiency()
    e = {n: s / 100 * (236.08 / spr) / tot for n, (spr, tot, s) in lmm.TABLE_8.items()}
    assert max(pub, key=pub.get) == 8 and pub[9] == pytest.approx(e[9] / e[8]) and round(pub[5], 2) == 0.99


def test_aggregate_over_seeds():
    recs = [{"method": "ql_cl_tl", "robots": 2, "seed": s, "success_rate": v, "steps_per_robot": 100.0 + s,
             "steps_per_robot_all_runs": 120.0 + s, "total_steps": 200.0, "total_steps_all_runs": 240.0,
             "efficiency_normalized": float("nan"), "runs": 100} for s, v in ((0, 0.9), (1, 1.0), (2, 0.95))]
    (agg,) = lmr.aggregate(recs, [0, 1, 2])
    assert agg["seeds"] == [0, 1, 2] and agg["runs"] == 300 and "seed" not in agg
    assert agg["success_rate_mean"] == pytest.approx(0.95)
    assert agg["success_rate_min"] == 0.9 and agg["success_rate_max"] == 1.0
    assert agg["steps_per_robot_all_runs_max"] == 122.0 and math.isnan(agg["efficiency_normalized_mean"])


def test_the_pooled_table_pools_the_seeds_runs():
    """2 of 3 runs, then 1 of 3: 3 of 6 pooled, Wilson's 95 % interval 0.188-0.812 by hand
    ((p + z^2/2n) / (1 + z^2/n) = 0.5, half-width z sqrt(p(1-p)/n + z^2/4n^2) / (1 + z^2/n) = 0.312)."""
    recs = [{"method": "ql_fleet", "robots": 3, "seed": s, "success_rate": k / 3, "successful_runs": k, "runs": 3,
             "steps_per_robot": 50.0 + s, "steps_per_robot_all_runs": 60.0 + s, "total_steps": 150.0,
             "total_steps_all_runs": 180.0, "efficiency_normalized": float("nan"), "label": "ql_fleet",
             "training_episodes": 0, "training_seconds": 0.0}
            for s, k in ((0, 2), (1, 1))]
    (agg,) = lmr.aggregate(recs, [0, 1])
    from qlmujoco.studies.library_multiagent_tables import table_pooled

    (row,) = table_pooled([agg]).splitlines()[1:]
    assert row.split() == ["3", "ql_fleet", "6", "50%", "19-81", "50.50", "60.50"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    (tmp / "small.txt").write_text(SMALL)
    out = tmp / "out"
    done = subprocess.run([sys.executable, "-m", "experiments.library_multiagent", "--library", str(tmp / "small.txt"),
                           "--robots", "1", "2", "--runs", "3", "--seeds", "0", "1", "--episode-scale", "0.3",
                           "--jobs", "1", "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=900,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    assert done.returncode == 0, done.stderr[-3000:]
    return out, done


def test_seeds_give_per_seed_and_aggregate_records(tiny_run):
    out, done = tiny_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["study"] == "library_multiagent" and summary["meta"]["seeds"] == [0, 1]
    records = summary["records"]
    per = [r for r in records if "seed" in r]
    agg = [r for r in records if "seeds" in r]
    methods = {r["method"] for r in per}
    assert {"ql_cl_tl", "ql_plain_13950", "ql_plain_27900", "prioritized", "cbs", "lower_bound"} <= methods
    assert {(r["method"], r["robots"], r["seed"]) for r in per if r["method"] in lmm.METHODS} == {
        (m, n, s) for m in lmm.METHODS if m != lmm.ESCAPED for n in (1, 2) for s in (0, 1)}  # escape: an option
    assert all(r["label"] and r["training_episodes"] >= 0 and "success_ci_low" in r for r in per)
    assert all(r["livelocks"] is not None for r in per if r["method"].startswith("ql_"))
    for a in agg:
        mine = [r for r in per if r["method"] == a["method"] and r["robots"] == a["robots"]]
        rates = [r["success_rate"] for r in mine]
        assert a["seeds"] == [0, 1] and a["success_rate_mean"] == pytest.approx(np.mean(rates))
        assert a["success_rate_min"] == min(rates) and a["success_rate_max"] == max(rates)
    for r in per:
        assert {"steps_per_robot", "steps_per_robot_all_runs", "success_rate", "efficiency"} <= set(r)
        if r["success_rate"] == 1:  # nothing finished beats the bound; over all runs nothing is below it either
            bound = next(b for b in per if b["method"] == "lower_bound" and b["robots"] == r["robots"]
                         and b["seed"] == r["seed"])
            assert r["total_steps_all_runs"] >= bound["total_steps"] - 1e-9
    assert "Ours over the seeds [0, 1]" in done.stdout and "total time" in done.stdout
    rows = list(csv.DictReader((out / "summary.csv").open()))
    assert len(rows) == len(records)


def test_training_json_has_the_certificate_per_seed(tiny_run):
    out, _ = tiny_run
    training = json.loads((out / "training.json").read_text())
    for s in ("0", "1"):
        ours = training["seeds"][s]["ql_cl_tl"]
        assert set(ours["not_arriving"]) == {"1", "2", "3", "4"}
        assert {"to_bay", "carry", "return", "total", "encounters"} <= set(ours["not_arriving_final"])
        assert len(ours["levels"]) == 45 and ours["total_seconds"] > 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and {"tables/seed_00.npz", "tables/seed_01.npz", "runs.jsonl", "summary.json",
                                     "training.json", "steps_and_efficiency.png", "training.png",
                                     "plain_ql.png"} <= set(manifest["files"])


def test_resume_recomputes_nothing(tiny_run, tmp_path):
    out, done = tiny_run
    before = json.loads((out / "summary.json").read_text())["records"]
    again = subprocess.run([sys.executable, "-m", "experiments.library_multiagent", "--library",
                            str(out.parent / "small.txt"), "--robots", "1", "2", "--runs", "3", "--seeds", "0", "1",
                            "--episode-scale", "0.3", "--jobs", "1", "--resume", "--out", str(out)], cwd=REPO,
                           capture_output=True, text=True, timeout=300, env={**os.environ, "PYTHONPATH": str(REPO)})
    assert again.returncode == 0, again.stderr[-2000:]
    assert "to compute" in again.stderr and ", 0 to compute" in again.stderr
    after = json.loads((out / "summary.json").read_text())["records"]
    strip = lambda recs: [{k: v for k, v in r.items() if k != "seconds"} for r in recs]  # noqa: E731
    assert json.dumps(strip(after)) == json.dumps(strip(before))


def run_cli(*args, cwd=REPO, timeout=120):
    return subprocess.run([sys.executable, "-m", "experiments.library_multiagent", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.mark.parametrize("args, says", [
    (["--robots", "107"], "106 free cells"),
    (["--n-cells", "inf"], "--n-cells must be a finite number"),
    (["--gamma", "nan"], "--gamma must be a finite number"),
    (["--runs", "0"], "--runs must be at least 1"),
    (["--seeds", "-1"], "--seeds must be at least 0"),
    (["--library", "nowhere"], "nowhere"),
])
def test_bad_options_are_one_line_and_exit_2(args, says, tmp_path):
    done = run_cli(*args, "--out", str(tmp_path / "out"))
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and says in done.stderr, done.stderr
    assert not (tmp_path / "out").exists()  # refused before any work


def test_a_malformed_library_is_refused_with_its_line(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text(SMALL.replace(".S.", ".S?"))
    done = run_cli("--library", str(bad), "--out", str(tmp_path / "out"))
    assert done.returncode == 2 and "Traceback" not in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert f"{bad}:3:3" in done.stderr and "'?'" in done.stderr


def test_a_bad_out_fails_before_any_work(tmp_path):
    taken = tmp_path / "taken"
    taken.write_text("")
    done = run_cli("--out", str(taken))
    assert done.returncode == 2 and done.stderr.strip().startswith("error: --out") and "is a file" in done.stderr
    assert "kernels" not in done.stderr and "Traceback" not in done.stderr
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            done = run_cli("--out", str(locked / "out"))
            assert done.returncode == 2 and "cannot write there" in done.stderr and "Traceback" not in done.stderr
        finally:
            locked.chmod(0o700)


def test_ctrl_c_keeps_the_finished_jobs(tmp_path):
    from test_experiment import _interrupt_when

    (tmp_path / "small.txt").write_text(SMALL)
    out = tmp_path / "out"
    status, err = _interrupt_when([sys.executable, "-m", "experiments.library_multiagent", "--library",
                                   str(tmp_path / "small.txt"), "--robots", "1", "2", "3", "--runs", "40",
                                   "--jobs", "1", "--out", str(out)], tmp_path, "training and evaluating", delay=2.0,
                                  timeout=300)
    assert status == 130, err
    assert "Traceback" not in err and "SystemError" not in err
    assert err.strip().splitlines()[-1].startswith("interrupted: "), err[-500:]
    assert "--resume" in err.strip().splitlines()[-1]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] is False and not [p for p in out.rglob("*") if ".tmp" in p.name]
    assert not (out / "summary.json").exists()


def test_report_lays_the_fleet_out_as_table_8(tiny_run):
    from qlmujoco.studies import report, report_fleet

    out, _ = tiny_run
    summary = json.loads((out / "summary.json").read_text())
    text = report_fleet.fleet_table(summary)
    assert "no published values" in text and "**pub. success %**" in text  # the small library is not Table 8's
    summary["meta"]["library"] = "library_2floor"
    rows = [line for line in report_fleet.fleet_table(summary).splitlines() if line.startswith("| 1 | ql_cl_tl")]
    agg = next(r for r in summary["records"] if "seeds" in r and r["method"] == "ql_cl_tl" and r["robots"] == 1)
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[2] == f"{100 * agg['success_rate_mean']:.0f} ({100 * agg['success_rate_min']:.0f}-"\
                       f"{100 * agg['success_rate_max']:.0f})"
    assert cells[1] == agg["label"] and cells[1].startswith("ql_cl_tl + arrival check")  # what ran
    assert cells[3] == f"{100 * agg['success_rate_mean_ci_low']:.0f}-{100 * agg['success_rate_mean_ci_high']:.0f}"
    assert cells[4] == "100" and cells[8] == "236.08" and cells[10] == "236.08"  # Table 8, one robot
    high = 100 * agg["success_rate_mean_ci_high"]
    assert cells[5] == ("within" if high >= 100 else f"**above ours by {100 - high:.1f} points**")
    assert "## Table 8" in report.build_report(out.parent)


def test_the_reports_verdict_compares_with_the_interval_both_ways():
    from qlmujoco.studies.report_fleet import _fleet_verdict

    assert _fleet_verdict(94.0, 0.90, 0.97) == "within"
    assert _fleet_verdict(94.0, 0.80, 0.92) == "**above ours by 2.0 points**"  # published above: not reached
    assert _fleet_verdict(94.0, 0.96, 0.99) == "below ours by 2.0 points"  # we are above the published rate
    assert _fleet_verdict(94.0, 0.94, 0.99) == "within"  # on the edge counts as within
    assert _fleet_verdict(None, 0.9, 1.0) == "-" and _fleet_verdict(94.0, float("nan"), 1.0) == "-"
