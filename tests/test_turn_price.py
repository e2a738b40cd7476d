"""Turns priced by kind (`qlmujoco.turn_price`): counts on a hand-made path, the planner against
brute force, and against the exact optimum that prices every turn alike."""

import itertools

import pytest

from qlmujoco import Pose, build_mdp, parse_map, path_from_actions
from qlmujoco.mdp import FORWARD, LEFT, RIGHT, RewardWeights
from qlmujoco.metrics import turn_kinds
from qlmujoco.planners import plan_optimal
from qlmujoco.turn_price import TurnPrices, path_price, plan_priced, turn_counts

F, L, R = FORWARD, LEFT, RIGHT
OPEN = parse_map("....\n....\n...1\n", name="open_price")


def test_a_path_with_one_turn_of_each_kind():
    # Start facing away from the first move (2 quarter turns in place), a move, a corner, a move,
    # a reversal (2 rotations between two moves), a move: 3 moves.
    grid = parse_map("1...\n....\n", name="kinds")
    start = Pose(0, 1, 2)  # row 0, col 1, facing west; the first move goes east
    path = path_from_actions(grid, start, [L, L, F, R, F, L, L, F])
    assert path.forward_moves == 3
    assert turn_counts(start.heading, path.move_headings()) == (2, 1, 1)
    in_place, corners = turn_kinds(start.heading, [int(h) for h in path.move_headings()])
    assert (in_place, corners) == (2 + 2 * 1, 1)  # metrics counts the reversal as 2 in place
    prices = TurnPrices(forward=10.0, in_place=17.0, corner=12.0, reversal=40.0)
    assert path_price(path, prices) == 3 * 10 + 2 * 17 + 12 + 40
    # each price reaches its own kind only
    assert path_price(path, TurnPrices(0, 1, 0, 0)) == 2
    assert path_price(path, TurnPrices(0, 0, 1, 0)) == 1
    assert path_price(path, TurnPrices(0, 0, 0, 1)) == 1
    with pytest.raises(ValueError):
        TurnPrices(1.0, -1.0, 1.0, 1.0)


def brute_force(grid, start, prices, max_len):
    """The least price over every action sequence up to ``max_len`` that visits every target:
    depth-first over the actions, stepping the pose by hand (`grid.HEADING_DROW`/`DCOL`) and
    pricing each move by the change of heading since the last one, as the module defines it."""
    from qlmujoco.grid import HEADING_DCOL, HEADING_DROW
    from qlmujoco.metrics import heading_change

    full = (1 << grid.n_targets) - 1
    best = [float("inf")]

    def visit(row, col):
        k = grid.target_index((row, col))
        return 0 if k is None or k < 0 else 1 << k

    def go(depth, row, col, heading, visited, last, cost):
        if cost >= best[0]:
            return
        if visited == full:
            best[0] = cost
            return
        if depth == max_len:
            return
        nxt = (row + HEADING_DROW[heading], col + HEADING_DCOL[heading])
        if grid.is_free(nxt):
            turn = (prices.in_place * heading_change(start.heading, heading) if last is None else
                    {0: 0.0, 1: prices.corner, 2: prices.reversal}[heading_change(last, heading)])
            go(depth + 1, *nxt, heading, visited | visit(*nxt), heading, cost + prices.forward + turn)
        for turn in (1, 3):
            go(depth + 1, row, col, (heading + turn) % 4, visited, last, cost)

    go(0, start.row, start.col, start.heading, visit(start.row, start.col), None, 0.0)
    return best[0]


@pytest.mark.parametrize("prices", [TurnPrices(10.0, 17.0, 12.0, 40.0), TurnPrices(10.0, 1.0, 30.0, 2.0),
                                    TurnPrices(1.0, 50.0, 0.5, 50.0)])
def test_the_priced_planner_is_the_brute_force_optimum(prices):
    grid = parse_map("...\n.#.\n..1\n", name="ring_price")
    mdp = build_mdp(grid, RewardWeights.preset("lars2023"))
    for start in (Pose(0, 0, 2), Pose(0, 0, 0), Pose(2, 0, 3)):
        path = plan_priced(mdp, start, prices)
        assert path.success
        assert path_price(path, prices) == pytest.approx(brute_force(grid, start, prices, 9))


def test_cheap_corners_and_dear_in_place_turns_change_the_path():
    # In row 2 of an open 3 x 4 floor, in column 0 facing the wall (heading 3), the target at the
    # other end of the row: the turn-alike optimum turns round on the spot and drives straight;
    # with in-place turns priced far above corners the planner turns a quarter only, steps out
    # of the row and rounds two corners.
    mdp = build_mdp(OPEN, RewardWeights.preset("lars2023"))
    start = Pose(2, 0, 3)
    alike = plan_optimal(mdp, start)
    dear_spot = TurnPrices(forward=1.0, in_place=100.0, corner=1.0, reversal=100.0)
    priced = plan_priced(mdp, start, dear_spot)
    assert priced.success and alike.success
    # west is a wall: the least on the spot is one quarter turn, where the turn-alike optimum makes two
    assert turn_counts(start.heading, priced.move_headings())[0] == 1
    assert turn_counts(start.heading, alike.move_headings())[0] == 2
    assert path_price(priced, dear_spot) < path_price(alike, dear_spot)
    # equal prices for every kind: the priced optimum costs what the turn-alike optimum does
    same = TurnPrices(forward=1.0, in_place=5.0, corner=5.0, reversal=10.0)
    assert path_price(plan_priced(mdp, start, same), same) == pytest.approx(path_price(alike, same))
