"""The lifelong planners (PIBT, LaCAM) on the library's book streams, under chapter 3's movement rule."""

from pathlib import Path

import numpy as np
import pytest

from qlmujoco.fleet import lifelong, tasks
from qlmujoco.fleet.bound import lower_bound
from qlmujoco.fleet.layout import parse_library

SMALL = (Path(__file__).parent / "data" / "fleet_small.txt").read_text(encoding="utf-8")
"""Two 3 x 3 floors: one bay, delivery points a (floor 0) and b (floor 1), one access channel."""


@pytest.fixture(scope="module")
def small():
    return parse_library(SMALL)


def test_the_library_graph_is_the_move_graph(small):
    g = lifelong.library_graph(small)
    for u in range(small.n_nodes):
        moves = {int(v) for v in small.next_node[u, :4] if v >= 0}
        assert {int(v) for v in g.neighbors[u] if v >= 0} == moves  # channel rides included


@pytest.mark.parametrize("planner", ["pibt", "lacam"])
def test_one_robot_drives_the_lower_bound(small, planner):
    """Alone, a robot on shortest paths serves the stream in exactly the bound's steps."""
    for task in tasks.evaluation_tasks(small, 1, 4, 5, seed=2):
        run, stats = lifelong.run_lifelong(small, task, 1, planner, seed=0, time_limit_s=5.0)
        assert run.success and run.total_steps == lower_bound(small, task)
        assert stats.timeouts == 0 and stats.steps == run.makespan


def test_lacam_serves_two_robots_validly(small):
    for k, task in enumerate(tasks.evaluation_tasks(small, 2, 3, 4, seed=0)):
        run, stats = lifelong.run_lifelong(small, task, 2, "lacam", seed=k, time_limit_s=5.0)
        assert run.success, run.failure  # run_from_positions replayed it under the index follow rule
        assert run.total_steps >= lower_bound(small, task)
        assert stats.resets >= 1  # a robot left and the planner went on with the other


def test_pibt_under_the_lower_index_rule_can_deadlock(small):
    """Robot 0 carries to b, where robot 1 has just delivered and now heads for the bay through
    the node robot 0 stands on: robot 0 may not follow robot 1 (a higher index), robot 1 prefers
    staying to the longer way round, and PIBT never pushes it: both wait until the step cap."""
    task = tasks.evaluation_tasks(small, 2, 1, 4, seed=0)[0]
    run, _ = lifelong.run_lifelong(small, task, 2, "pibt", seed=1, max_steps=40)
    assert not run.success and run.failure.startswith("step cap")
    assert np.all(run.positions[-10:] == run.positions[-1])  # frozen


def test_a_bad_planner_name_is_refused(small):
    task = tasks.evaluation_tasks(small, 1, 1, 2, seed=0)[0]
    with pytest.raises(ValueError, match="planner must be one of"):
        lifelong.run_lifelong(small, task, 1, "astar")
