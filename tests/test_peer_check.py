"""qlmujoco.studies.peer_check: pymapf's PIBT and LaCAM beside ours on tiny instances, every
plan judged by the validator; skipped where pymapf (the [peers] extra) is not installed."""

import numpy as np
import pytest

pytest.importorskip("pymapf")

from qlmujoco.mapf.graph import grid_graph  # noqa: E402
from qlmujoco.studies import peer_check  # noqa: E402

OPEN = np.ones((4, 4), dtype=bool)
WALLED = np.array([[c == "." for c in row] for row in ["....", ".##.", "....", "#..."]])


@pytest.mark.parametrize("free, starts, goals", [
    (OPEN, [0, 5, 15], [15, 10, 0]),
    (WALLED, [0, 3, 14], [14, 0, 3]),
])
def test_both_sides_solve_tiny_instances_and_same_priorities_give_the_same_cost(free, starts, goals):
    graph = grid_graph(free)
    records = peer_check.run_instance(graph, free, np.array(starts), np.array(goals), 5.0)
    assert {(r["method"], r["who"]) for r in records} == {(m, w) for m in peer_check.METHODS for w in ("ours", "pymapf")}
    assert all(r["solved"] for r in records), [r["why"] for r in records if not r["solved"]]
    same = {r["who"]: r["soc"] for r in records if r["method"] == "pibt/same"}
    assert same["ours"] <= same["pymapf"]
    # their plan, converted to our nodes, joins the same starts and goals
    theirs = peer_check.theirs("pibt/same", free, starts, goals, 5.0)
    assert theirs[0].tolist() == starts and theirs[-1].tolist() == goals


def test_the_judge_rejects_what_the_validator_rejects():
    graph = grid_graph(np.ones((1, 3), dtype=bool))
    swap = np.array([[0, 1], [1, 0]])
    ok, why = peer_check.judge(graph, swap, [0, 1], [1, 0])
    assert not ok and "swap" in why
    ok, why = peer_check.judge(graph, np.array([[0, 2], [1, 2]]), [0, 2], [1, 1])
    assert not ok and "goals" in why
    assert peer_check.judge(graph, None, [0], [1]) == (False, "no plan")


def test_sum_of_costs_counts_each_last_arrival():
    # robot 0 arrives at t=1, leaves and is back at t=3; robot 1 never moves
    paths = np.array([[0, 5], [1, 5], [2, 5], [1, 5]])
    assert peer_check.sum_of_costs(paths, [1, 5]) == 3


def test_a_tiny_run_prints_its_table_and_no_finding(capsys):
    peer_check.main(["--robots", "3", "--instances", "2", "--size", "12", "--time-limit", "2"])
    out = capsys.readouterr().out
    assert "| 3 | pibt/same |" in out and "FINDING" not in out


def test_bad_option_is_one_line_exit_2(capsys):
    with pytest.raises(SystemExit) as exit_:
        peer_check.main(["--robots", "0"])
    assert exit_.value.code == 2
    assert "--robots must be at least 1" in capsys.readouterr().err
