"""grid_study on maps from real robots (--map FILE.map --cell-size --targets) and on maps with more
targets than the tabular method holds (the tour planner and the greedy baselines only)."""

import json

import numpy as np
import pytest

from qlmujoco.studies.grid_study import main

WAREHOUSE = """type octile
height 6
width 8
map
........
.@@@.@@.
........
.TT..TT.
........
...@@...
"""


def many_target_map(tmp_path, k=17):
    """A 6 x 8 open map with k targets in a header (more than the tabular MDP's 16)."""
    free = [(r, c) for r in range(6) for c in range(8) if (r, c) != (5, 7)][:k]
    path = tmp_path / "many.txt"
    path.write_text(f"name: many\ntargets: {' '.join(f'{r},{c}' for r, c in free)}\n" + "........\n" * 6)
    return path


def test_an_imported_movingai_map_runs_the_whole_study(tmp_path):
    (tmp_path / "wh.map").write_text(WAREHOUSE)
    out = tmp_path / "out"
    summary = main(["--map", str(tmp_path / "wh.map"), "--cell-size", "0.5", "--targets", "0,0", "4,7", "2,3",
                    "--seeds", "1", "--episodes", "3000", "--repeats", "1", "--out", str(out)])
    assert summary["meta"]["map"] == "wh" and summary["meta"]["cell_size"] == 0.5
    names = [r["planner"] for r in summary["planners"]]
    assert names == ["ql", "dijkstra", "astar", "bfs", "optimal"]
    assert all(r["success_rate"] == 1.0 for r in summary["planners"] if r["planner"] != "ql")
    assert (out / "per_start.csv").is_file() and (out / "paths.png").is_file()


def test_an_imported_map_needs_its_cell_size_and_targets(tmp_path, capsys):
    (tmp_path / "wh.map").write_text(WAREHOUSE)
    with pytest.raises(SystemExit) as err:
        main(["--map", str(tmp_path / "wh.map"), "--targets", "0,0"])
    assert err.value.code == 2 and "needs --cell-size" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--map", str(tmp_path / "wh.map"), "--cell-size", "0.5", "--targets", "1,1"])
    assert "target 1 at (1, 1) is an obstacle cell after conversion" in capsys.readouterr().err


def test_past_the_tabular_limit_the_study_runs_the_planners_that_apply_and_says_why(tmp_path, capsys):
    pytest.importorskip("ortools.constraint_solver.pywrapcp")  # the routing extra (in [test])
    out = tmp_path / "out"
    summary = main(["--map", str(many_target_map(tmp_path)), "--repeats", "1", "--routing-solutions", "2",
                    "--out", str(out)])
    names = [r["planner"] for r in summary["planners"]]
    assert names == ["tour", "dijkstra", "astar", "bfs"]
    assert set(summary["meta"]["left_out"]) == {"ql", "optimal", "vi_greedy"}
    assert "holds at most 16 targets" in summary["meta"]["left_out"]["ql"]
    printed = capsys.readouterr()
    assert "Left out: QL, Optimal, value iteration" in printed.out
    assert all(r["success_rate"] == 1.0 for r in summary["planners"])
    assert all(r["cost_gap"] >= -1e-9 or np.isnan(r["cost_gap"]) for r in summary["planners"] if "cost_gap" in r)
    assert json.loads((out / "summary.json").read_text())["meta"]["tour_method"] == "routing"


def test_without_or_tools_the_tour_planner_is_left_out_too_with_how_to_install(tmp_path, monkeypatch, capsys):
    import qlmujoco.tour as tour

    monkeypatch.setattr(tour, "routing_available", lambda: False)
    summary = main(["--map", str(many_target_map(tmp_path)), "--repeats", "1", "--out", str(tmp_path / "out")])
    assert [r["planner"] for r in summary["planners"]] == ["dijkstra", "astar", "bfs"]
    assert "ortools" in summary["meta"]["left_out"]["tour"]
    assert "left out Tour" in capsys.readouterr().err
