"""The action dependency graph (Hoenig et al. 2019) on hand-made plans, executed with point robots."""

import numpy as np
import pytest

from qlmujoco.warehouse.adg import ADGState, build_adg, clock_schedule, execute, positions_at


def test_edges_of_a_three_robot_plan_by_hand():
    # 2 x 4 grid, nodes row-major:  0 1 2 3 / 4 5 6 7
    # A: 1 2 3 3   B: 0 1 2 6   C: 5 5 1 0   (B follows A twice, C follows B into 1)
    plan = np.array([[1, 0, 5], [2, 1, 5], [3, 2, 1], [3, 6, 0]])
    adg = build_adg(plan)
    assert [m.tolist() for m in adg.moves] == [[[1, 2, 0], [2, 3, 1]],
                                               [[0, 1, 0], [1, 2, 1], [2, 6, 2]],
                                               [[5, 1, 1], [1, 0, 2]]]
    # leave 1 (A, step 0) -> B enters 1 (step 0), C enters 1 (step 1); B leaves 1 (step 1) -> C
    # enters 1 (step 1); A leaves 2 (step 1) -> B enters 2 (step 1); B leaves 0 (step 0) -> C enters 0 (step 2)
    assert set(adg.edges) == {((0, 0), (1, 0)), ((0, 0), (2, 0)), ((1, 1), (2, 0)), ((0, 1), (1, 1)),
                              ((1, 0), (2, 1))}
    assert len(adg.edges) == 5
    assert adg.needs[1] == (((0, 0),), ((0, 1),), ())
    assert adg.needs[2] == (((0, 0), (1, 1)), ((1, 0),))
    assert adg.needs[0] == ((), ())
    assert adg.plan_steps == 3 and adg.n_moves == 7 and not adg.group_members


def test_a_robot_coming_back_has_no_edge_on_itself():
    adg = build_adg(np.array([[0], [1], [0], [1]]))
    assert adg.edges == () and adg.n_moves == 3


def test_a_cell_left_twice_is_entered_only_after_the_last_leave():
    # corridor 0 1 2 3: robot 0 goes 1 -> 2 -> 1 -> 0; robot 1 comes 3 -> 2 -> 1 behind it
    plan = np.array([[1, 3], [2, 3], [1, 3], [0, 2], [0, 1]])
    adg = build_adg(plan)
    assert set(adg.edges) == {((0, 0), (1, 1)), ((0, 1), (1, 0)), ((0, 2), (1, 1))}
    assert adg.needs[1] == (((0, 1),), ((0, 2),))  # robot 0's last leave of node 1, not its first


def test_the_execution_rule_waits_for_every_dependency():
    plan = np.array([[1, 0, 5], [2, 1, 5], [3, 2, 1], [3, 6, 0]])
    state = ADGState(build_adg(plan))
    assert [state.can_start(i) for i in range(3)] == [True, False, False]
    state.start(0)
    assert not state.can_start(1)  # A's move is under way, not done
    state.finish(0)
    assert [state.can_start(i) for i in range(3)] == [True, True, False]  # C also needs B's move 1
    state.start(1)
    state.finish(1)
    assert not state.can_start(2)
    state.start(0)
    state.finish(0)
    state.start(1)
    state.finish(1)
    assert state.can_start(2)
    with pytest.raises(ValueError):
        state.finish(2)


def _corridor():
    # 1 x 8 corridor: robot 0 from 2 to 6, robot 1 right behind it from 1 to 5, following every step
    return np.array([[2, 1], [3, 2], [4, 3], [5, 4], [6, 5]])


def _occupancy_overlaps(adg, start_nodes, starts, ends):
    """Pairs of robots whose stays on one node overlap in time (a stay runs from the start of the
    move into the node, or 0, to the end of the move out of it, or forever)."""
    stays = {}
    for i, m in enumerate(adg.moves):
        node, since = int(start_nodes[i]), 0.0
        for a in range(m.shape[0]):
            stays.setdefault(node, []).append((since, ends[i][a], i))
            node, since = int(m[a, 1]), starts[i][a]
        stays.setdefault(node, []).append((since, np.inf, i))
    bad = []
    for node, spans in stays.items():
        for s1, e1, i in spans:
            for s2, e2, j in spans:
                if i < j and s1 < e2 - 1e-9 and s2 < e1 - 1e-9:
                    bad.append((node, i, j))
    return bad


def _closest(adg, start_nodes, starts, ends, horizon):
    xy = lambda node: (0.0, float(node))  # noqa: E731 (cell centres one unit apart)
    return min(np.hypot(*(lambda p: p[0] - p[1])(positions_at(adg, start_nodes, starts, ends, xy, t)))
               for t in np.linspace(0.0, horizon, 4001))


def test_two_robots_in_a_corridor_the_first_slowed_the_second_waits():
    plan = _corridor()
    adg = build_adg(plan)
    duration = lambda i, a: 3.0 if i == 0 else 1.0  # noqa: E731 (robot 0 three times slower)
    starts, ends = execute(adg, duration)
    # the follower enters each cell only once the leader has left it and arrived
    assert all(starts[1][a] >= ends[0][a] for a in range(4))
    assert starts[1].tolist() == [3.0, 6.0, 9.0, 12.0] and ends[0].tolist() == [3.0, 6.0, 9.0, 12.0]
    assert _occupancy_overlaps(adg, plan[0], starts, ends) == []
    assert _closest(adg, plan[0], starts, ends, 14.0) >= 1.0 - 1e-9  # a cell apart at all times
    # by the plan's clock the same robots share cells and come within a third of a cell
    cs, ce = clock_schedule(adg, duration, step_time=1.0)
    assert _occupancy_overlaps(adg, plan[0], cs, ce)
    assert _closest(adg, plan[0], cs, ce, 14.0) < 0.4


def test_unit_moves_by_hand_and_the_clock_keeps_the_plan():
    plan = np.array([[1, 0, 5], [2, 1, 5], [3, 2, 1], [3, 6, 0]])
    adg = build_adg(plan)
    starts, ends = execute(adg, lambda i, a: 1.0)
    planned = [m[:, 2].astype(float).tolist() for m in adg.moves]
    # by hand: A 0, 1; B's moves each wait for A's into the same cell to end: 1, 2, then 3; C's first
    # waits for B's move 1 (ends at 3), its second for B's move 0: 3, 4
    assert [s.tolist() for s in starts] == [[0, 1], [1, 2, 3], [3, 4]]
    cs, _ = clock_schedule(adg, lambda i, a: 1.0, step_time=1.0)
    assert [s.tolist() for s in cs] == planned


def test_a_rotating_cycle_starts_together_instead_of_deadlocking():
    # 2 x 2 block, nodes 0 1 / 2 3: every robot enters the node the next one leaves, in one step
    plan = np.array([[0, 1, 3, 2], [1, 3, 2, 0]])
    adg = build_adg(plan)
    assert len(adg.group_members) == 1 and sorted(adg.group_members[0]) == [(0, 0), (1, 0), (2, 0), (3, 0)]
    assert adg.edges == ()
    starts, _ = execute(adg, lambda i, a: 1.0 + i)
    assert [s[0] for s in starts] == [0.0, 0.0, 0.0, 0.0]
    # a cycle that must wait: robot 4 leaves node 0, then robot 0 enters it and the rotation follows
    plan = np.array([[5, 1, 3, 2, 0], [5, 1, 3, 2, 4], [0, 1, 3, 2, 4], [1, 3, 2, 0, 4]])
    adg = build_adg(plan)
    assert set(adg.edges) == {((4, 0), (0, 0)), ((4, 0), (3, 0))}
    starts, ends = execute(adg, lambda i, a: 2.0 if i == 4 else 1.0)
    assert starts[4].tolist() == [0.0] and starts[0].tolist() == [2.0, 3.0]
    assert [starts[i].tolist() for i in (1, 2, 3)] == [[3.0], [3.0], [3.0]]  # with robot 0's second move
