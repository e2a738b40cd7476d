"""Turns priced by kind: the exact optimum of a path cost that tells a turn in place from a corner
and a reversal (chapter 4's energy planner, item 5 of issue 24).

The grid MDP (`qlmujoco.mdp`) prices every turn action alike, so its exact optimum
(`planners.plan_optimal`) cannot prefer a corner, which a controller rounds on the move, to a
turn on the spot. Measured on the simulated robot they differ (the energy study's fit by kind:
about 17-18 J a quarter turn in place against 11-13 J a corner). Here a path costs

    forward x cells  +  in_place x (quarter turns before the first move)
                     +  corner x (quarter turns between two moves)  +  reversal x (reversals)

(`path_price`; the kinds as `metrics.turn_kinds` counts them, a reversal being a half turn on the
spot between two moves), and `plan_priced` finds the path of least cost that visits every target
by Dijkstra's algorithm on the MDP's states augmented with the heading of the last move (Dijkstra
1959; the augmentation makes the price of a rotation depend on what comes before and after it,
which the MDP's states alone do not record). Rotations themselves are priced when the next move
is made, from the change of heading between moves, so rotations after the last move cost nothing,
as `metrics` does not count them. Four-move action set (forward, left, right) only.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, fields

import numpy as np

from .mdp import FORWARD, LEFT, MDP, N_HEADINGS, RIGHT
from .metrics import heading_change
from .path import Path, Pose

NO_MOVE = N_HEADINGS
"""The last-move slot of a state before the first move."""
ROTATION_TIE = 1e-9
"""Cost of each rotation action, J: breaks ties towards fewer rotations (three lefts for one right)."""


@dataclass(frozen=True)
class TurnPrices:
    """The price of each part of a path, J (e.g. fitted battery energy).

    Attributes:
        forward: per forward move that changes cell. in_place: per quarter turn before the first
        move. corner: per quarter turn between two moves. reversal: per half turn between two moves.
    """

    forward: float
    in_place: float
    corner: float
    reversal: float

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
                raise ValueError(f"TurnPrices.{f.name} must be a finite number >= 0, got {value!r}")


def turn_counts(start_heading: int, move_headings) -> tuple[int, int, int]:
    """(quarter turns before the first move, corners, reversals) of the moves in
    ``move_headings`` from ``start_heading``; ``in place + 2 x reversals`` is `metrics.turn_kinds`'s
    in-place count."""
    moves = [int(h) for h in move_headings]
    if not moves:
        return 0, 0, 0
    changes = [heading_change(a, b) for a, b in zip(moves[:-1], moves[1:])]
    return heading_change(start_heading, moves[0]), sum(c == 1 for c in changes), sum(c == 2 for c in changes)


def path_price(path: Path, prices: TurnPrices) -> float:
    """The priced cost of ``path`` (module docstring), J."""
    start, corners, reversals = turn_counts(path.start.heading, path.move_headings())
    return (prices.forward * path.forward_moves + prices.in_place * start + prices.corner * corners
            + prices.reversal * reversals)


def _move_price(prices: TurnPrices, last: int, heading: int, start_heading: int) -> float:
    if last == NO_MOVE:
        return prices.forward + prices.in_place * heading_change(start_heading, heading)
    change = heading_change(last, heading)
    return prices.forward + (prices.corner if change == 1 else prices.reversal if change == 2 else 0.0)


def plan_priced(mdp: MDP, start: Pose, prices: TurnPrices) -> Path:
    """The path from ``start`` of least `path_price` that visits every target (a failed `Path`
    when none does). Dijkstra over (MDP state, heading of the last move or `NO_MOVE`); a blocked
    move is never taken."""
    s0 = mdp.start_state(start.row, start.col, start.heading)
    n_masks = mdp.n_masks
    best = {(s0, NO_MOVE): 0.0}
    parent: dict = {}
    queue = [(0.0, s0, NO_MOVE)]
    goal = None
    while queue:
        cost, s, last = heapq.heappop(queue)
        if cost > best.get((s, last), math.inf):
            continue
        if mdp.terminal[s]:
            goal = (s, last)
            break
        heading = (s // n_masks) % N_HEADINGS
        for a in (FORWARD, LEFT, RIGHT):
            if mdp.collision[s, a]:
                continue
            nxt = int(mdp.next_state[s, a])
            if a == FORWARD:
                step, new_last = _move_price(prices, last, heading, start.heading), heading
            else:
                step, new_last = ROTATION_TIE, last
            key, total = (nxt, new_last), cost + step
            if total < best.get(key, math.inf):
                best[key], parent[key] = total, ((s, last), a)
                heapq.heappush(queue, (total, nxt, new_last))
    if goal is None:
        poses = np.array([[start.row, start.col, start.heading]], dtype=np.int64)
        return Path("priced", start, np.empty(0, dtype=np.int8), poses, 0, 0, "no path visits every target")
    actions, node = [], goal
    while node in parent:
        node, a = parent[node]
        actions.append(a)
    from .path import path_from_actions

    return path_from_actions(mdp.grid_map, start, actions[::-1], planner="priced")
