"""qlmujoco.mapf.pibt: PIBT against the test's own plan checker and a brute-force optimum, its
follow rules, seeded determinism and the rotation model on hand cases."""

import numpy as np
import pytest
from mapf_oracle import check_plan, free_mask, optimal_sum_of_costs, sum_of_costs

from qlmujoco.mapf import pibt
from qlmujoco.mapf.graph import grid_graph

# a corridor of 5 cells with a one-cell pocket above its middle: robot 0 from the west end to
# (1, 3), robot 1 from the east end to (1, 1); they cannot pass each other without the pocket
POCKET = free_mask("""
##.##
.....
""")


def _lifelong(free, n, steps, follow="any", seed=0, action_model="grid4"):
    """A lifelong PIBT run on ``free`` with goals redrawn on arrival; returns positions,
    headings (or None) and the number of goals reached per robot."""
    g = grid_graph(free)
    rng = np.random.default_rng(seed)
    cells = np.flatnonzero(g.free)
    pos = rng.choice(cells, n, replace=False).astype(np.int32)
    goals = rng.choice(cells, n, replace=False)
    head = rng.integers(0, 4, n).astype(np.int8) if action_model == "rotation" else None
    planner = pibt.PIBTPlanner(follow=follow)
    planner.reset(g, action_model, n, seed)
    rows, heads, reached = [pos], [head], np.zeros(n, dtype=int)
    for _ in range(steps):
        pos, head = planner.step(pos, head, goals, 1.0)
        rows.append(pos)
        heads.append(head)
        arrived = pos == goals
        reached += arrived
        goals = np.where(arrived, rng.choice(cells, n), goals)
    return np.array(rows), (np.array(heads) if action_model == "rotation" else None), reached


def test_corridor_swap_through_the_side_pocket():
    g = grid_graph(POCKET)
    starts, goals = [5, 9], [8, 6]
    best = optimal_sum_of_costs(POCKET, starts, goals)
    for seed in range(20):
        paths = pibt.solve(g, starts, goals, seed=seed, max_steps=60)
        assert paths is not None, f"seed {seed}"
        assert check_plan(POCKET, paths) == []
        assert paths[0].tolist() == starts and paths[-1].tolist() == goals
        assert (paths == 2).any()  # the pocket was used: the only way past
        assert sum_of_costs(paths, goals) >= best


def test_pibt_refuses_to_swap_in_a_plain_corridor():
    # 1 x 3, both robots must pass each other: impossible; PIBT must not "solve" it by a swap
    free = free_mask("...")
    assert optimal_sum_of_costs(free, [0, 2], [2, 0]) is None
    assert pibt.solve(grid_graph(free), [0, 2], [2, 0], max_steps=30) is None


SMALL = free_mask("""
....
.#..
....
""")


def _small_instances(count, seed=7):
    rng = np.random.default_rng(seed)
    cells = np.flatnonzero(SMALL.ravel())
    for _ in range(count):
        n = int(rng.integers(2, 4))
        starts, goals = rng.choice(cells, n, replace=False), rng.choice(cells, n, replace=False)
        yield starts.tolist(), goals.tolist()


def test_small_instances_against_the_brute_force_optimum():
    g = grid_graph(SMALL)
    solved = 0
    for starts, goals in _small_instances(12):
        best = optimal_sum_of_costs(SMALL, starts, goals)
        assert best is not None  # the 3 x 4 ring-like map admits every 2 to 3 robot instance
        paths = pibt.solve(g, starts, goals, seed=0, max_steps=100)
        if paths is None:
            continue
        solved += 1
        assert check_plan(SMALL, paths) == []
        assert paths[0].tolist() == starts and paths[-1].tolist() == goals
        assert sum_of_costs(paths, goals) >= best
    assert solved == 12  # PIBT is incomplete, but its random ties undo these livelocks within 100 steps


def test_each_robot_alone_takes_a_shortest_path():
    # one robot has no one to yield to: its cost is the BFS distance (a flipped sort would not be)
    g = grid_graph(SMALL)
    for start, goal in [(0, 11), (4, 7), (9, 2)]:
        paths = pibt.solve(g, [start], [goal])
        assert sum_of_costs(paths, [goal]) == optimal_sum_of_costs(SMALL, [start], [goal])


@pytest.mark.parametrize("follow", ["lower", "none"])
def test_follow_rules_hold_and_are_not_vacuous(follow):
    free = np.ones((4, 4), dtype=bool)
    rows, _, reached = _lifelong(free, 9, 120, follow=follow, seed=3)
    assert check_plan(free, rows, follow=follow) == []
    assert reached.sum() > 0
    # the same run with following allowed breaks the stricter rule: the check above can fail
    rows_any, _, _ = _lifelong(free, 9, 120, follow="any", seed=3)
    assert check_plan(free, rows_any) == []
    assert check_plan(free, rows_any, follow=follow) != []


def test_lifelong_every_robot_keeps_reaching_goals():
    # on a graph where every edge lies on a cycle, PIBT brings every robot to its goal in
    # finite time (the paper's Theorem 2): over 300 steps each robot reaches several
    free = np.ones((5, 5), dtype=bool)
    rows, _, reached = _lifelong(free, 8, 300, seed=1)
    assert check_plan(free, rows) == []
    assert reached.min() >= 3


def test_seeded_runs_repeat_and_seeds_differ():
    free = np.ones((5, 5), dtype=bool)
    a, _, _ = _lifelong(free, 8, 60, seed=4)
    b, _, _ = _lifelong(free, 8, 60, seed=4)
    c, _, _ = _lifelong(free, 8, 60, seed=5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_priority_rises_while_away_and_resets_on_the_goal():
    g = grid_graph(np.ones((1, 4), dtype=bool))
    planner = pibt.PIBTPlanner(tiebreak="index")
    planner.reset(g, "grid4", 2, 0)
    goals = np.array([3, 0])
    p1 = planner.priorities(np.array([0, 1]), goals)
    p2 = planner.priorities(np.array([1, 0]), goals)  # robot 1 on its goal now
    p3 = planner.priorities(np.array([2, 0]), np.array([3, 2]))  # robot 1 given a new goal
    assert p1.tolist() == [0, 1 / 3]
    assert p2.tolist() == [1, 1 / 3]
    assert p3.tolist() == [2, 1 / 3]


def test_rotation_robot_facing_away_turns_twice_then_moves():
    g = grid_graph(free_mask("..."))
    planner = pibt.PIBTPlanner()
    planner.reset(g, "rotation", 1, 0)
    pos, head = np.array([2]), np.array([0], dtype=np.int8)  # at the east end facing east
    rows, heads = [pos], [head]
    for _ in range(4):
        pos, head = planner.step(pos, head, np.array([0]), 1.0)
        rows.append(pos)
        heads.append(head)
    assert np.array(rows)[:, 0].tolist() == [2, 2, 2, 1, 0]
    assert np.array(heads)[:, 0].tolist() == [0, 1, 2, 2, 2]  # clockwise twice (a tie), then forward
    assert check_plan(g.free.reshape(1, 3), np.array(rows), np.array(heads)) == []


def test_rotation_follower_waits_while_the_robot_ahead_turns():
    # robot 1 at (0, 2) faces west, its goal (0, 3) behind it; robot 0 at (0, 1) faces east,
    # its goal (0, 2): robot 0 must wait the two turns out, then both move in the same step
    g = grid_graph(free_mask("...."))
    planner = pibt.PIBTPlanner()
    planner.reset(g, "rotation", 2, 0)
    pos, head, goals = np.array([1, 2]), np.array([0, 2], dtype=np.int8), np.array([2, 3])
    rows, heads = [pos], [head]
    for _ in range(3):
        pos, head = planner.step(pos, head, goals, 1.0)
        rows.append(pos)
        heads.append(head)
    assert np.array(rows).tolist() == [[1, 2], [1, 2], [1, 2], [2, 3]]
    assert np.array(heads).tolist() == [[0, 2], [0, 3], [0, 0], [0, 0]]


def test_rotation_lifelong_plans_are_valid():
    free = free_mask("""
    ......
    .##.#.
    ......
    .#.##.
    ......
    """)
    rows, heads, reached = _lifelong(free, 10, 150, seed=2, action_model="rotation")
    assert check_plan(free, rows, heads) == []
    assert reached.sum() >= 10


def test_bad_input_is_refused():
    g = grid_graph(np.ones((2, 2), dtype=bool))
    planner = pibt.PIBTPlanner()
    planner.reset(g, "grid4", 2, 0)
    with pytest.raises(ValueError, match="share a position"):
        planner.step([0, 0], None, [1, 2])
    with pytest.raises(ValueError, match="no headings"):
        planner.step([0, 1], [0, 0], [1, 2])
    with pytest.raises(ValueError, match="not a free node"):
        planner.step([0, 9], None, [1, 2])
    with pytest.raises(ValueError, match="follow"):
        pibt.PIBTPlanner(follow="index")
    planner.reset(g, "rotation", 2, 0)
    with pytest.raises(ValueError, match="headings"):
        planner.step([0, 1], [0, 4], [1, 2])
