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

On an 8-move path (`qlmujoco.diagonal`, ``path.start.n_headings == 8``) a diagonal move is
sqrt(2) cells long, turns stay in 90-degree units (a 45-degree change of direction counts 0.5,
so both models' turns measure the same rotation), and the cost adds ``sqrt(2) * forward_cost``
per diagonal, half ``turn_cost`` per 45-degree turn action (`mdp.TURN8_SHARE`) and
``-weights.diagonal`` per diagonal next to an obstacle (which needs the map's
``obstacles``).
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


def heading_change8(a: int, b: int) -> int:
    """Rotation between 8-model headings ``a`` and ``b`` in 45-degree units, the short way (0..4)."""
    d = (b - a) % 8
    return min(d, 8 - d)


def count_turns(start_heading: int, move_headings, n_headings: int = 4) -> tuple[float, float]:
    """(turns from the start pose, turns after the first move) for moves in ``move_headings``, in
    90-degree units (with ``n_headings`` 8, a 45-degree change counts 0.5)."""
    previous = start_heading
    turns = []
    for h in move_headings:
        turns.append(heading_change(previous, int(h)) if n_headings == 4 else heading_change8(previous, int(h)) / 2)
        previous = int(h)
    if not turns:
        return 0, 0
    return sum(turns), sum(turns[1:])


def turn_kinds(start_heading: int, move_headings, n_headings: int = 4) -> tuple[float, float]:
    """(in-place turns, corners), in 90-degree units, of moves in ``move_headings``: the rotation
    before the first move and every reversal between two moves (2 units each) are turns in place;
    a quarter turn between two moves is a corner, which a controller can round. They add up to
    the turns of `count_turns`. With ``n_headings`` 8: in 90-degree units, any change short of a
    reversal between two moves a corner."""
    if n_headings == 8:
        changes8 = [heading_change8(a, int(b)) for a, b in zip([start_heading, *move_headings[:-1]], move_headings)]
        if not changes8:
            return 0, 0
        return (changes8[0] + sum(c for c in changes8[1:] if c == 4)) / 2, sum(c for c in changes8[1:] if c < 4) / 2
    changes = [heading_change(a, int(b)) for a, b in zip([start_heading, *move_headings[:-1]], move_headings)]
    if not changes:
        return 0, 0
    corners = sum(1 for c in changes[1:] if c == 1)
    return changes[0] + 2 * sum(1 for c in changes[1:] if c == 2), corners


def path_metrics(path: Path, cell_size: float, weights: RewardWeights, obstacles=None) -> PathMetrics:
    """Metrics of ``path`` on a grid of ``cell_size`` metres, cost under ``weights``; ``obstacles``
    (the map's, bool (rows, cols)) is needed only for an 8-move path under a diagonal penalty."""
    if path.start.n_headings == 8:
        return _path_metrics8(path, cell_size, weights, obstacles)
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


def _path_metrics8(path: Path, cell_size: float, weights: RewardWeights, obstacles) -> PathMetrics:
    from .diagonal import path_diagonals
    from .mdp import TURN8_SHARE

    moves = path.forward_moves
    turns, after_first = count_turns(path.start.heading, path.move_headings(), 8)
    turn_actions = int(np.count_nonzero((path.actions == LEFT) | (path.actions == RIGHT)))
    if obstacles is None and weights.diagonal != 0:
        raise ValueError("path_metrics: the cost of an 8-move path under a diagonal penalty needs the map's obstacles")
    diagonals, near = path_diagonals(path, obstacles) if obstacles is not None else (
        int(np.count_nonzero(np.abs(np.diff(path.poses[:, :2], axis=0)).sum(axis=1) == 2)), 0)
    length_cells = (moves - diagonals) + np.sqrt(2.0) * diagonals
    return PathMetrics(
        success=path.success,
        forward_moves=moves,
        length_m=float(length_cells * cell_size),
        turns=turns,
        turns_after_first_move=after_first,
        turn_actions=turn_actions,
        cost=float(length_cells * weights.forward_cost + turn_actions * TURN8_SHARE * weights.turn_cost
                   - near * weights.diagonal),
    )
