"""Path metrics, computed the same way for every planner.

* length: forward moves that changed cell times the cell size, in metres (the convention of the
  dissertation's Q-learning rows; its baseline rows counted cells including the start, one more).
* turns: 90-degree units between the start heading and the direction of the first move, and
  between the directions of consecutive moves; a reversal counts 2. Rotations after the last move
  are not part of the path's geometry and are not counted.
* turns after the first move: the same without the initial rotation (the published Q-learning
  rows' convention, for comparison only).
* cost: the objective the reward encodes, ``moves * forward_cost + turn actions * turn_cost``
  (``RewardWeights.forward_cost`` and ``turn_cost``), the quantity the ``optimal`` planner
  minimises.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mdp import LEFT, RIGHT, RewardWeights
from .path import Path


@dataclass(frozen=True)
class PathMetrics:
    """Metrics of one path (units in the field names)."""

    success: bool
    forward_moves: int
    length_m: float
    turns: int
    turns_after_first_move: int
    turn_actions: int
    cost: float


def heading_change(a: int, b: int) -> int:
    """Rotation between headings ``a`` and ``b`` in 90-degree units, the short way (0, 1 or 2)."""
    d = (b - a) % 4
    return 2 if d == 2 else (0 if d == 0 else 1)


def count_turns(start_heading: int, move_headings) -> tuple[int, int]:
    """(turns from the start pose, turns after the first move) for moves in ``move_headings``."""
    previous = start_heading
    turns = []
    for h in move_headings:
        turns.append(heading_change(previous, int(h)))
        previous = int(h)
    if not turns:
        return 0, 0
    return sum(turns), sum(turns[1:])


def turn_kinds(start_heading: int, move_headings) -> tuple[int, int]:
    """(in-place turns, corners), in 90-degree units, of moves in ``move_headings``: the rotation
    before the first move and every reversal between two moves (2 units each) are turns in place;
    a quarter turn between two moves is a corner, which a controller can round. They add up to
    the turns of `count_turns`."""
    changes = [heading_change(a, int(b)) for a, b in zip([start_heading, *move_headings[:-1]], move_headings)]
    if not changes:
        return 0, 0
    corners = sum(1 for c in changes[1:] if c == 1)
    return changes[0] + 2 * sum(1 for c in changes[1:] if c == 2), corners


def path_metrics(path: Path, cell_size: float, weights: RewardWeights) -> PathMetrics:
    """Metrics of ``path`` on a grid of ``cell_size`` metres, cost under ``weights``."""
    moves = path.forward_moves
    turns, after_first = count_turns(path.start.heading, path.move_headings())
    turn_actions = int(np.count_nonzero((path.actions == LEFT) | (path.actions == RIGHT)))
    return PathMetrics(
        success=path.success,
        forward_moves=moves,
        length_m=moves * cell_size,
        turns=turns,
        turns_after_first_move=after_first,
        turn_actions=turn_actions,
        cost=moves * weights.forward_cost + turn_actions * weights.turn_cost,
    )
