"""The lars_map1 experiment end to end, on a small budget."""

import csv
import json

from experiments.grid_study import main

REQUIRED = ("planner", "path_length_m", "path_length_m_sd", "turns", "turns_sd", "turns_after_first_move",
            "planning_time_ms", "success_rate")


def test_lars_map1_writes_every_output(tmp_path, capsys):
    out = tmp_path / "run"
    main(["--seeds", "2", "--episodes", "3000", "--repeats", "1", "--out", str(out)], map_name="lars_map1")
    printed = capsys.readouterr().out
    for label in ("QL", "Dijkstra", "A*", "BFS", "Optimal", "13.65 ± 1.32"):
        assert label in printed
    files = {p.name for p in out.iterdir()}
    assert {"summary.csv", "summary.json", "per_start.csv", "training_curve.png", "paths.png", "tables"} <= files
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]
    assert sorted(p.name for p in (out / "tables").iterdir()) == ["seed_00.npz", "seed_01.npz"]
    summary = json.loads((out / "summary.json").read_text())
    records = {r["planner"]: r for r in summary["planners"]}
    assert list(records) == ["ql", "dijkstra", "astar", "bfs", "optimal"]
    for r in records.values():
        assert all(k in r for k in REQUIRED)
    # Every baseline and the optimum succeed from every start; lengths of the greedy baselines agree.
    for name in ("dijkstra", "astar", "bfs", "optimal"):
        assert records[name]["success_rate"] == 1.0 and records[name]["n_paths"] == 524
    assert records["dijkstra"]["path_length_m"] == records["bfs"]["path_length_m"]
    # Nothing beats the optimum on its own cost.
    for name in ("ql", "dijkstra", "astar", "bfs"):
        assert records[name]["cost"] >= records["optimal"]["cost"] - 1e-9
    with open(out / "per_start.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 524 * 4 + 524 * 2
    with open(out / "summary.csv") as f:
        assert [r["planner"] for r in csv.DictReader(f)] == list(records)
