"""The exact optimum once per study: every start planned from the one backward pass of
`exact.optimal_costs` (`exact.optimal_actions_from_costs`) costs what a Dijkstra search from that
start (`exact.optimal_actions`) costs, on small maps, from every start state; and its path is a
real one (no collision, ends with every target visited)."""

import numpy as np
import pytest

from qlmujoco import build_mdp, load_map
from qlmujoco.exact import optimal_actions, optimal_actions_from_costs, optimal_costs
from qlmujoco.grid import parse_map
from qlmujoco.planners import plan_optimal, planners_for
from qlmujoco.path import Pose

MAPS = {
    "corridor": "1..#2\n.#...\n...#3",
    "turny": "1.#..\n..#.2\n.....\n3#...",
    "dead_end": "1...\n.##.\n.#2.\n.#..",
}


def _cost_of(mdp, s0, actions):
    """The actions' cost counted here (forward_cost per move, turn_cost per turn), after checking
    that they are legal and end in a terminal state."""
    s, cost = s0, 0.0
    for a in actions:
        assert not mdp.collision[s, a]
        cost += mdp.weights.forward_cost if a == 0 else mdp.weights.turn_cost
        s = mdp.next_state[s, a]
    assert mdp.terminal[s]
    return cost


@pytest.mark.parametrize("name", list(MAPS))
@pytest.mark.parametrize("weights", ["lars2023", "cba2022"])
def test_planning_from_the_one_pass_costs_what_a_search_per_start_costs(name, weights):
    mdp = build_mdp(parse_map(MAPS[name], name=name), weights)
    costs = optimal_costs(mdp)
    starts = mdp.evaluation_starts()
    assert len(starts) > 20
    for s0 in starts:
        want_actions, want = optimal_actions(mdp, int(s0))
        got_actions, got = optimal_actions_from_costs(mdp, costs, int(s0))
        assert got == pytest.approx(want, rel=1e-12) and _cost_of(mdp, int(s0), got_actions) == pytest.approx(want)
        assert _cost_of(mdp, int(s0), want_actions) == pytest.approx(want)


def test_a_start_with_no_finite_cost_to_go_gives_no_actions():
    mdp = build_mdp(parse_map(MAPS["corridor"], name="c"), "lars2023")
    costs = optimal_costs(mdp)
    s0 = int(mdp.evaluation_starts()[0])
    costs[s0] = np.inf
    actions, cost = optimal_actions_from_costs(mdp, costs, s0)
    assert len(actions) == 0 and cost == np.inf


def test_a_cost_to_go_of_another_mdp_is_refused():
    mdp = build_mdp(parse_map(MAPS["turny"], name="t"), "lars2023")
    costs = optimal_costs(mdp)
    with pytest.raises(ValueError, match="one value per state"):
        optimal_actions_from_costs(mdp, costs[:-1], 0)
    with pytest.raises(ValueError, match="not this MDP's"):  # costs too low to follow
        optimal_actions_from_costs(mdp, np.where(np.isfinite(costs), costs * 0.5, costs), int(mdp.evaluation_starts()[0]))


def test_the_study_planner_uses_the_pass_and_matches_the_search_on_lars_map1():
    mdp = build_mdp(load_map("lars_map1"), "lars2023")
    from_pass = planners_for(mdp, cost_to_go=optimal_costs(mdp))["optimal"]
    for start in [Pose(0, 0, 0), Pose(3, 5, 2), Pose(9, 15, 1)]:
        if not mdp.grid_map.is_free(start.cell):
            continue
        a, b = from_pass(start), plan_optimal(mdp, start)
        s0 = mdp.start_state(*start.cell, start.heading)
        assert a.success and b.success
        assert _cost_of(mdp, s0, a.actions) == pytest.approx(_cost_of(mdp, s0, b.actions))


def _cost8_of(mdp, s0, actions):
    """The actions' cost counted from the 8-move MDP's own ``action_cost`` table, state by state,
    after checking that they are legal and end in a terminal state."""
    s, cost = s0, 0.0
    for a in actions:
        assert not mdp.collision[s, a]
        cost += mdp.action_cost[s, a]
        s = mdp.next_state[s, a]
    assert mdp.terminal[s]
    return cost


@pytest.mark.parametrize("name", ["turny", "dead_end"])
@pytest.mark.parametrize("penalty", [0.0, -0.5])
def test_the_eight_move_mdp_is_walked_too_and_costs_what_its_search_costs(name, penalty):
    """The 8-move MDP prices each action from its table (sqrt(2) per diagonal, the near-obstacle
    penalty): the pass, the walk and the per-start search all read it, state by state; a search
    that read one state's row for every state would miss the counted cost."""
    import dataclasses

    from qlmujoco.mdp import RewardWeights

    weights = dataclasses.replace(RewardWeights.preset("lars2023"), diagonal=penalty)
    mdp = build_mdp(parse_map(MAPS[name], name=name), weights, moves=8)
    costs = optimal_costs(mdp)
    diagonal_used = False
    for s0 in mdp.evaluation_starts():
        want_actions, want = optimal_actions(mdp, int(s0))
        got_actions, got = optimal_actions_from_costs(mdp, costs, int(s0))
        assert got == pytest.approx(want, rel=1e-12)
        assert _cost8_of(mdp, int(s0), got_actions) == pytest.approx(want)
        assert _cost8_of(mdp, int(s0), want_actions) == pytest.approx(want)
        s = int(s0)
        for a in got_actions:  # a diagonal costs at least sqrt(2) forward moves
            diagonal_used |= bool(mdp.action_cost[s, a] > 1.2 * mdp.weights.forward_cost)
            s = mdp.next_state[s, a]
    assert diagonal_used, "no optimal path took a diagonal: the maps do not test the diagonal cost"
