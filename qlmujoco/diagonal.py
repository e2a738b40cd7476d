"""The 8-move action model (``moves=8``): the single-robot MDP with diagonal moves (issue 25,
dissertation section 4.2).

Headings: eight, 45 degrees apart counter-clockwise from +x (row + 1), ``(drow, dcol)`` =
`search.DROW8`/`DCOL8`; even headings are the orthogonal model's (heading 2k here is heading k
there), odd ones the diagonals. Actions stay three: 0 forward one cell along the heading, 1 turn
left 45 degrees, 2 turn right 45 degrees. A 45-degree turn pays half a 90-degree turn's reward,
``(step + turn) / 2`` (`mdp.TURN8_SHARE`), so a turn of 90 degrees is two turn actions (two steps
of the MDP, two entries of ``turn_actions``) that cost together what the orthogonal model's one
90-degree turn costs (``turn_cost``); the path metrics count it as one turn (`metrics.count_turns`,
in 90-degree units: a 45-degree change of direction is half a turn). With this the 8-move model
holds every orthogonal path at the same cost, and its optimum is never dearer.

Dynamics: a forward move is blocked (the robot stays, a collision) when the cell ahead is an
obstacle or off the grid, and a diagonal also when either cell it cuts past, ``(row + drow, col)``
or ``(row, col + dcol)``, is an obstacle (no corner cutting: `search.can_step8`).

Reward of a forward move that is not blocked: ``step * length`` with length 1 (orthogonal) or
sqrt(2) (diagonal) cells, the living penalty paid per cell of distance so that the reward still
ranks paths by length; plus ``diagonal`` (`RewardWeights.diagonal`, the reward term of
``--diagonal-penalty W``: ``diagonal = -W``) on a diagonal **next to an obstacle**: one whose
source or destination cell has an obstacle or the grid border among its eight neighbours (the
3 x 3 block around each of the two cells; the two cells it cuts past are free by the rule above,
so this names the diagonals that pass within one cell of a shelf). A blocked move and a target pay as in
the orthogonal model (`qlmujoco.mdp`).

Reference: the grid model and reward of dissertation sections 2.1.1 and 2.2.2, extended as its
section 4.2 proposes ("an expanded action space, perhaps with a reward function that penalizes
diagonal movements near obstacles").
"""

from __future__ import annotations

import numpy as np

from .search import DCOL8, DROW8, SQRT2

N_HEADINGS8 = 8
MOVES = (4, 8)
"""The action models: 4 (the dissertation's orthogonal moves, the default) and 8 (diagonals)."""


def check_moves(moves) -> int:
    """``moves`` if it is 4 or 8, else ValueError naming what is allowed."""
    if isinstance(moves, bool) or moves not in MOVES:
        raise ValueError(f"moves must be 4 (orthogonal) or 8 (with diagonals), got {moves!r}")
    return int(moves)


def check_diagonal_penalty(w) -> float:
    """``w`` as a float if it is a finite number >= 0 (the magnitude of the near-obstacle
    penalty), else ValueError."""
    if isinstance(w, bool) or not isinstance(w, (int, float, np.floating, np.integer)) or not np.isfinite(w) or w < 0:
        raise ValueError(f"the diagonal penalty must be a finite number >= 0, got {w!r}")
    return float(w)


def near_obstacle_cells(obstacles: np.ndarray) -> np.ndarray:
    """bool (rows, cols): cells with an obstacle or the grid border among their eight neighbours."""
    padded = np.pad(obstacles, 1, constant_values=True)
    rows, cols = obstacles.shape
    near = np.zeros((rows, cols), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr or dc:
                near |= padded[1 + dr:1 + dr + rows, 1 + dc:1 + dc + cols]
    return near


def diagonal_near_obstacle(obstacles: np.ndarray, r: int, c: int, k: int) -> bool:
    """True when the diagonal move from (r, c) along odd heading ``k`` is next to an obstacle (see
    the module docstring); False for an orthogonal heading."""
    if k % 2 == 0:
        return False
    near = near_obstacle_cells(obstacles)
    return bool(near[r, c] or near[r + DROW8[k], c + DCOL8[k]])


def forward_steps8(grid_map, weights):
    """Per (cell, heading) of the 8-move model, in dense order (cell-major, 8 headings): the
    `mdp._ForwardSteps` fields (`mdp._forward_steps` over the eight headings), with ``fwd_reward``
    (the forward move's reward before a target's) and ``fwd_cost`` (its cost, ``-fwd_reward``
    where not blocked) filled in."""
    from dataclasses import replace

    from .mdp import _forward_steps

    steps = _forward_steps(grid_map, DROW8, DCOL8)
    blocked = steps.blocked
    cell, h = np.divmod(np.arange(steps.n_cell_headings), N_HEADINGS8)
    r, c = np.divmod(cell, grid_map.cols)
    diagonal = h % 2 == 1
    r2 = np.where(blocked, r, r + np.asarray(DROW8)[h])
    c2 = np.where(blocked, c, c + np.asarray(DCOL8)[h])
    near = near_obstacle_cells(grid_map.obstacles)
    near_diag = diagonal & ~blocked & (near[r, c] | near[r2, c2])
    length = np.where(diagonal, SQRT2, 1.0)
    fwd_reward = np.where(blocked, weights.step + weights.collision,
                          weights.step * length + weights.diagonal * near_diag)
    return replace(steps, fwd_reward=fwd_reward, fwd_cost=np.where(blocked, np.inf, -fwd_reward))


def path_diagonals(path, obstacles: np.ndarray) -> tuple[int, int]:
    """(diagonal moves, diagonal moves next to an obstacle) of an 8-move ``path``."""
    p = path.poses
    moved = np.any(p[1:, :2] != p[:-1, :2], axis=1)
    near = near_obstacle_cells(obstacles)
    n_diag = n_near = 0
    for i in np.flatnonzero(moved):
        a, b = p[i, :2], p[i + 1, :2]
        if abs(a[0] - b[0]) + abs(a[1] - b[1]) == 2:
            n_diag += 1
            n_near += int(near[a[0], a[1]] or near[b[0], b[1]])
    return n_diag, n_near
