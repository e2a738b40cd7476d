"""The energy study: fits against known coefficients, the comparisons on hand-made runs, a tiny
study end to end (with resume), and the one report built from tiny runs of every experiment."""

import csv
import json
import math

import numpy as np
import pytest

from qlmujoco.studies import energy_study as es
from qlmujoco.fits import fit_linear, t_quantile


@pytest.mark.parametrize("dof, expected", [(1, 12.7062047), (2, 4.3026527), (5, 2.5705818), (30, 2.0422725)])
def test_t_quantile_matches_tables(dof, expected):
    assert t_quantile(0.975, dof) == pytest.approx(expected, abs=1e-6)
    assert t_quantile(0.025, dof) == pytest.approx(-expected, abs=1e-6)


def synthetic_runs(a, b, c, noise, n=80, seed=3, in_place=None):
    """Runs whose battery energy is a * length + b * turns + c (+ noise); with ``in_place`` (J per
    turn in place) those turns cost that and the corners b."""
    rng = np.random.default_rng(seed)
    length = rng.uniform(10, 18, n)
    corners = rng.integers(2, 10, n).astype(float)
    spots = rng.integers(0, 5, n).astype(float)
    turns = corners + spots
    energy = a * length + b * (turns if in_place is None else corners) + (0 if in_place is None else in_place * spots)
    energy = energy + c + rng.normal(0, noise, n)
    return [{"success": True, "planner": "ql", "path_length_m": L, "turns": T, "in_place_turns": P,
             "corner_turns": K, "battery_energy_j": E, "time_s": E / 15, "effort_rad": 2 * L}
            for L, T, P, K, E in zip(length, turns, spots, corners, energy)]


def test_the_fit_by_kind_of_turn_tells_a_turn_in_place_from_a_corner():
    # 22 J per turn in place, 8 J per corner: the per-kind fit gets both back, one turn price
    # cannot, and its residuals show it.
    runs = synthetic_runs(120.0, 8.0, 40.0, noise=1.0, in_place=22.0)
    kind = es.fit_runs(runs)[es.BY_KIND]
    assert kind["coef"]["b_p"]["value"] == pytest.approx(22.0, abs=0.5)
    assert kind["coef"]["b_c"]["value"] == pytest.approx(8.0, abs=0.5)
    assert kind["residual_sd_j"] == pytest.approx(1.0, rel=0.25)
    assert kind["single_turn_residual_sd_j"] > 3 * kind["residual_sd_j"]
    assert es.kinds_matter(kind)
    # When both kinds cost the same, it does not matter.
    same = es.fit_runs(synthetic_runs(120.0, 15.0, 40.0, noise=1.0))[es.BY_KIND]
    assert not es.kinds_matter(same)


def test_fit_recovers_known_coefficients():
    exact = es.fit_runs(synthetic_runs(120.0, 15.0, 40.0, noise=0.0))["battery_energy_j"]["coef"]
    assert (exact["a"]["value"], exact["b"]["value"], exact["c"]["value"]) == pytest.approx((120, 15, 40), rel=1e-9)
    noisy = es.fit_runs(synthetic_runs(120.0, 15.0, 40.0, noise=5.0))
    coef = noisy["battery_energy_j"]["coef"]
    for name, truth in (("a", 120.0), ("b", 15.0)):
        assert coef[name]["low"] < truth < coef[name]["high"]
        assert coef[name]["high"] - coef[name]["low"] < 0.1 * truth
    # Time is energy / 15 W: its coefficients are 1/15 of the energy's.
    assert noisy["time_s"]["coef"]["a"]["value"] == pytest.approx(coef["a"]["value"] / 15)
    # Failed runs are left out, whatever their numbers.
    rows = synthetic_runs(120.0, 15.0, 40.0, noise=0.0) + [
        {"success": False, "planner": "ql", "path_length_m": 1.0, "turns": 99.0, "in_place_turns": 0,
         "corner_turns": 99.0, "battery_energy_j": 0.0, "time_s": 0.0, "effort_rad": 0.0}]
    assert es.fit_runs(rows)["battery_energy_j"]["coef"]["b"]["value"] == pytest.approx(15.0)


def test_interval_coverage_is_about_95_percent():
    covered = 0
    for seed in range(200):
        coef = fit_linear({"a": np.arange(12.0), "b": np.arange(12.0) % 3},
                          2.0 * np.arange(12.0) + np.random.default_rng(seed).normal(0, 1, 12))["coef"]
        covered += coef["a"]["low"] < 2.0 < coef["a"]["high"]
    assert 180 <= covered <= 198  # 95 % of 200 = 190; binomial sd 3


def test_collinear_fit_is_nan_with_a_reason():
    f = fit_linear({"a": [1.0, 2.0, 3.0, 4.0], "b": [2.0, 4.0, 6.0, 8.0]}, [1.0, 2.0, 3.0, 4.5])
    assert math.isnan(f["coef"]["a"]["value"]) and "collinear" in f["note"]


def test_calibrated_weights_price_cells_and_turns_in_joules():
    fit = es.fit_runs(synthetic_runs(120.0, 15.0, 40.0, noise=0.0))["battery_energy_j"]
    w, info = es.calibrated_weights(fit, cell_size=0.5)
    assert (w.forward_cost, w.turn_cost) == pytest.approx((60.0, 15.0))
    assert info["turn_over_cell"] == pytest.approx(0.25)


def run(planner, start, energy, ok=True):
    return {"planner": planner, "row": start, "col": 0, "heading": 0, "success": ok, "battery_energy_j": energy}


def test_wins_and_ranking_on_hand_made_runs():
    rows = [run("ql", 0, 10.0), run("ql", 1, 20.0), run("ql", 2, 5.0, ok=False), run("ql", 3, 7.0),
            run("bfs", 0, 12.0), run("bfs", 1, 20.0), run("bfs", 2, 1.0), run("bfs", 3, 6.0)]
    w = es.wins(rows, "ql", "bfs")
    assert w == {"starts": 3, "less": pytest.approx(1 / 3), "equal": pytest.approx(1 / 3)}
    r = es.ranking(rows + [run("astar", s, e) for s, e in ((0, 12.0), (1, 20.0), (3, 6.0))], ["ql", "bfs", "astar"])
    assert r["starts"] == 3  # start 2 failed for QL: left out for every planner
    assert r["order"] == [["ql"], ["astar", "bfs"]]  # means 37/3 < 38/3 = 38/3: A* and BFS tie
    assert r["means"]["ql"] == pytest.approx(37 / 3)


TINY_MAP = "name: tiny_energy\ncell_size: 0.5\n1....\n.##..\n....2\n"


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    root = tmp_path_factory.mktemp("energy")
    (root / "tiny_energy.txt").write_text(TINY_MAP)
    argv = ["--maps", str(root / "tiny_energy.txt"), "--starts", "3", "--robust-starts", "1", "--sweep-starts", "2",
            "--turn-costs", "0", "4.55", "--controllers", "vector_field", "--jobs", "1", "--out", str(root / "results" / "energy_study")]
    return root, argv, es.main(argv)


def test_tiny_study_writes_every_output(tiny_study):
    root, _, summary = tiny_study
    out = root / "results" / "energy_study"
    for name in es.OUTPUTS:
        assert (out / name).exists(), name
    records = summary["records"]
    assert [r["planner"] for r in records] == list(es.PLANNERS)
    expected = set(es.SUMMARY_FIELDS) | {f"{k}_sd" for k in es.METRICS}
    on_disk = json.loads((out / "summary.json").read_text())
    assert all(set(r) == expected for r in on_disk["records"])
    assert all(r["runs"] == 3 for r in records)
    # Battery energy = motors + electronics (15 W by default) over the run's time.
    for r in records:
        if r["success_rate"] > 0:
            assert r["battery_energy_j"] > r["motor_energy_j"] > r["mechanical_energy_j"] > 0
    fit = summary["fits"]["tiny_energy"]["vector_field"]["battery_energy_j"]
    assert set(fit["coef"]) == {"a", "b", "c"} and fit["n"] == sum(
        round(r["success_rate"] * r["runs"]) for r in records if r["planner"] in es.REWARD_PLANNERS)
    assert len(summary["robustness"]) == 1 + 2 * len(es.UNCERTAIN) + 1  # and the tyre scrub in place only
    assert {r["turn_penalty"] for r in summary["sweep"]} == {0.0, 4.55}
    assert sum(r["least_energy"] for r in summary["sweep"]) == 2
    with open(out / "runs.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["meta"]["runs"] == len({r["key"] for r in rows})


def test_tiny_study_resumes_to_the_same_summary(tiny_study, capsys):
    _, argv, summary = tiny_study
    capsys.readouterr()
    again = es.main(argv + ["--resume"])
    assert "0 to run" in capsys.readouterr().err
    for key in ("records", "fits", "comparisons", "robustness", "sweep"):
        assert json.dumps(again[key], default=str) == json.dumps(summary[key], default=str), key


def test_report_builds_from_tiny_runs_of_every_experiment(tiny_study):
    import re

    from qlmujoco.studies import run_all
    from qlmujoco.studies.grid_study import main as grid_main

    root, _, _ = tiny_study
    results = root / "results"
    tiny = ["--seeds", "1", "--episodes", "3000", "--repeats", "1"]
    grid_main(tiny + ["--out", str(results / "lars_map1")], map_name="lars_map1")
    grid_main(tiny + ["--out", str(results / "cba_library")], map_name="cba_library", schedule="cba2022",
              reward="cba2022")
    # experiments.all runs lars_map2 in its own process, records its time, then builds the report.
    assert run_all.main(["--results", str(results), "--only", "lars_map2",
                         "--set", "lars_map2=--seeds 1 --episodes 3000 --repeats 1"]) == 0
    report = (results / "REPORT.md").read_text()
    for heading in ("### Table 1: cba_library", "### Table 2: lars_map1", "### Table 3: lars_map2",
                    "## Energy study", "### Fits", "### Robustness", "### Turn-penalty sweep", "## Run times"):
        assert heading in report, heading
    # The deterministic Dijkstra row of Table 2: our length in cells incl. the start next to the
    # published length, Turns>1st next to the published turns, both reproduced.
    row = next(line for line in report.splitlines() if line.startswith("| Dijkstra | 13.69"))
    assert "| 14.19 ± 1.14 | 14.19 ± 1.15 | reproduced |" in row
    assert "| 9.65 ± 1.88 | 9.65 ± 1.89 | reproduced |" in row
    assert re.search(r"\| lars_map2 \| \d+ \| ok \|", report)
    links = re.findall(r"\]\(([^)]+\.png)\)", report)
    assert len(links) >= 4 + 3 * 2 and all((results / link).exists() for link in links)


def test_turns_by_kind_from_a_record_and_their_three_prices():
    from qlmujoco.studies.energy_study import fit_three_kinds, kind_counts

    # 2 quarter turns before the first move, then a corner and a reversal: turns 2 + 1 + 2 = 5,
    # after the first move 3; metrics counts in place 2 + 2 (the reversal), corners 1.
    rec = {"turns": 5, "turns_after_first_move": 3, "in_place_turns": 4, "corner_turns": 1}
    assert kind_counts(rec) == (2, 1, 1)
    # hand-made runs with known prices: 20 J/m, 17 J a quarter turn on the spot, 12 J a corner, 45 J
    # a reversal, 100 J fixed, plus a little noise
    rng = np.random.default_rng(3)
    rows = []
    for k in range(40):
        s, c, r, length = int(rng.integers(0, 3)), int(rng.integers(0, 6)), int(rng.integers(0, 2)), float(rng.uniform(2, 9))
        rows.append({"path_length_m": length, "turns": s + c + 2 * r, "turns_after_first_move": c + 2 * r,
                     "in_place_turns": s + 2 * r, "corner_turns": c,
                     "battery_energy_j": 20 * length + 17 * s + 12 * c + 45 * r + 100 + rng.normal(0, 0.5)})
    fit = fit_three_kinds(rows)
    assert fit["reversal_measured"]
    for k, v in (("a", 20), ("b_s", 17), ("b_c", 12), ("b_r", 45)):
        assert fit["coef"][k]["value"] == pytest.approx(v, abs=1.0)
    # no reversal among the runs: priced as two quarter turns in place
    no_rev = [dict(r, in_place_turns=r["turns"] - r["turns_after_first_move"]) for r in rows if kind_counts(r)[2] == 0]
    fit = fit_three_kinds(no_rev)
    assert not fit["reversal_measured"]
    assert fit["coef"]["b_r"]["value"] == pytest.approx(2 * fit["coef"]["b_s"]["value"])
