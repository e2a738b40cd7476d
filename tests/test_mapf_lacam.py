"""qlmujoco.mapf.lacam: completeness against a brute-force search on small instances, plans
checked by the test's own checker, the lifelong planner's time limit and fallback."""

import time

import numpy as np
import pytest
from mapf_oracle import check_plan, free_mask, optimal_sum_of_costs, sum_of_costs

from qlmujoco.layouts import warehouse_layout
from qlmujoco.mapf import lacam, pibt
from qlmujoco.mapf.graph import grid_graph

POCKET = free_mask("""
##.##
.....
""")
SMALL = free_mask("""
....
.#..
....
""")
TEE = free_mask("""
#.#
...
""")


def _instances():
    """(free, starts, goals): hand cases, solvable or not, and seeded ones on SMALL."""
    yield POCKET, [5, 9], [9, 5]        # the full swap PIBT cannot do: needs the pocket twice
    yield free_mask("..."), [0, 2], [2, 0]   # no plan: they cannot pass
    yield TEE, [3, 5, 1], [5, 3, 1]     # a swap through a T with the stem held: no plan
    yield TEE, [3, 5], [5, 3]           # the same with the stem free: a plan
    rng = np.random.default_rng(11)
    cells = np.flatnonzero(SMALL.ravel())
    for _ in range(8):
        n = int(rng.integers(2, 4))
        yield SMALL, rng.choice(cells, n, replace=False).tolist(), rng.choice(cells, n, replace=False).tolist()


@pytest.mark.parametrize("follow", ["any", "lower"])
def test_lacam_solves_exactly_the_solvable_instances(follow):
    for free, starts, goals in _instances():
        best = optimal_sum_of_costs(free, starts, goals, follow=follow)
        result = lacam.solve_result(grid_graph(free), starts, goals, follow=follow, seed=0)
        if best is None:
            assert result.status == "no_solution" and result.plan is None, (starts, goals)
            continue
        assert result.status == "solved", (starts, goals, follow)
        paths = result.plan
        assert check_plan(free, paths, follow=follow) == []
        assert paths[0].tolist() == starts and paths[-1].tolist() == goals
        assert sum_of_costs(paths, goals) >= best


def test_pibt_fails_the_full_pocket_swap_lacam_does_not():
    g = grid_graph(POCKET)
    assert all(pibt.solve(g, [5, 9], [9, 5], seed=s, max_steps=60) is None for s in range(5))
    paths = lacam.solve(g, [5, 9], [9, 5], seed=0)
    assert check_plan(POCKET, paths) == [] and paths[-1].tolist() == [9, 5]


def test_one_shot_is_seeded():
    free = np.ones((4, 4), dtype=bool)
    starts, goals = [0, 5, 10, 15, 3], [15, 10, 5, 0, 12]
    a = lacam.solve(grid_graph(free), starts, goals, seed=3)
    b = lacam.solve(grid_graph(free), starts, goals, seed=3)
    assert np.array_equal(a, b) and check_plan(free, a) == []


def _warehouse(n, seed):
    m = warehouse_layout(30, 30, 1, seed=0)
    g = grid_graph(~m.obstacles)
    rng = np.random.default_rng(seed)
    cells = np.flatnonzero(g.free)
    return g, rng.choice(cells, n, replace=False), rng.choice(cells, n, replace=False)


def test_lifelong_step_keeps_its_time_limit_and_falls_back_to_pibt():
    g, starts, goals = _warehouse(64, 0)  # LaCAM needs seconds here
    planner = lacam.LaCAMPlanner()
    planner.reset(g, "grid4", 64, 0)
    t = time.perf_counter()
    nxt, head = planner.step(starts, None, goals, 0.05)
    took = time.perf_counter() - t
    assert planner.last_status == "fallback" and head is None
    assert took < 1.0  # 0.8 x 0.05 s of search, then one PIBT step; generous for a loaded machine
    free = g.free.reshape(g.height, g.width)
    assert check_plan(free, np.array([starts, nxt])) == []


def test_lifelong_runs_are_valid_and_reach_goals():
    free = free_mask("""
    ......
    .##.#.
    ......
    .#.##.
    ......
    """)
    for model in ("grid4", "rotation"):
        g = grid_graph(free)
        rng = np.random.default_rng(5)
        cells = np.flatnonzero(g.free)
        n = 8
        pos = rng.choice(cells, n, replace=False).astype(np.int32)
        goals = rng.choice(cells, n)  # goals may coincide in a lifelong stream
        head = np.zeros(n, dtype=np.int8) if model == "rotation" else None
        planner = lacam.LaCAMPlanner()
        planner.reset(g, model, n, 5)
        rows, heads, reached, statuses = [pos], [head], 0, set()
        for _ in range(60):
            pos, head = planner.step(pos, head, goals, 0.05)
            statuses.add(planner.last_status)
            rows.append(pos)
            heads.append(head)
            arrived = pos == goals
            reached += arrived.sum()
            goals = np.where(arrived, rng.choice(cells, n), goals)
        assert check_plan(free, np.array(rows), np.array(heads) if model == "rotation" else None) == []
        assert reached >= 20 and "solved" in statuses and statuses <= {"solved", "at_goals", "fallback"}


def test_all_on_their_goals_wait():
    g = grid_graph(np.ones((2, 2), dtype=bool))
    planner = lacam.LaCAMPlanner()
    planner.reset(g, "grid4", 2, 0)
    nxt, _ = planner.step([0, 3], None, [0, 3], 1.0)
    assert nxt.tolist() == [0, 3] and planner.last_status == "at_goals"


def test_one_shot_refuses_shared_goals():
    with pytest.raises(ValueError, match="distinct goals"):
        lacam.solve(grid_graph(np.ones((2, 2), dtype=bool)), [0, 1], [3, 3])
