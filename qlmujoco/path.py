"""The `Path` every planner returns: poses and actions from a start pose on the grid.

A path is what a planner asks the robot to do, action by action (0 forward, 1 left, 2 right), with
the pose after each action. It converts to world waypoints, every cell centre visited in order,
for a path-following controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import HEADING_DCOL, HEADING_DROW, GridMap
from .mdp import FORWARD, LEFT, RIGHT, N_HEADINGS


@dataclass(frozen=True)
class Pose:
    """A grid pose: cell (row, col) and heading (0 +x, 1 +y, 2 -x, 3 -y); with ``n_headings`` 8
    (the 8-move model, `qlmujoco.diagonal`) heading h faces h * 45 degrees (0 +x, 2 +y, 4 -x, 6 -y)."""

    row: int
    col: int
    heading: int
    n_headings: int = 4

    @property
    def cell(self) -> tuple[int, int]:
        return (self.row, self.col)

    @property
    def yaw(self) -> float:
        """Heading in radians in the world frame (0 faces +x, counter-clockwise positive)."""
        return self.heading * np.pi / 2 if self.n_headings == 4 else self.heading * (2 * np.pi / self.n_headings)


@dataclass(frozen=True, eq=False)
class Path:
    """A planned path on a grid.

    Attributes:
        planner: name of the planner that made it.
        start: the start pose.
        actions: int8 (n,), the actions in order.
        poses: int64 (n + 1, 3), (row, col, heading) before the first action and after each one.
        visited: bit set of the targets visited by the end (bit i: target i).
        collisions: number of forward moves that were blocked.
        failure: None for a path that visits every target without collision, else the reason.
    """

    planner: str
    start: Pose
    actions: np.ndarray
    poses: np.ndarray
    visited: int
    collisions: int
    failure: str | None = None

    @property
    def success(self) -> bool:
        return self.failure is None

    @property
    def forward_moves(self) -> int:
        """Forward moves that changed cell."""
        return int(np.count_nonzero(np.any(self.poses[1:, :2] != self.poses[:-1, :2], axis=1)))

    def cells(self) -> list[tuple[int, int]]:
        """Cells visited in order, the start cell first; a cell is repeated only when the path
        returns to it later (a reversal gives ``A, B, A``)."""
        rc = self.poses[:, :2]
        keep = np.ones(len(rc), dtype=bool)
        keep[1:] = np.any(rc[1:] != rc[:-1], axis=1)
        return [(int(r), int(c)) for r, c in rc[keep]]

    def waypoints(self, grid_map: GridMap) -> np.ndarray:
        """World (x, y) in metres of every cell centre visited, in order, float64 (m, 2)."""
        cells = np.asarray(self.cells(), dtype=np.float64)
        return grid_map.cell_size * (cells + 0.5)

    def move_headings(self) -> np.ndarray:
        """Heading of each forward move that changed cell, in order."""
        moved = np.any(self.poses[1:, :2] != self.poses[:-1, :2], axis=1)
        return self.poses[1:, 2][moved]

    def __repr__(self) -> str:
        status = "ok" if self.success else f"failed: {self.failure}"
        return (
            f"Path({self.planner}, start={self.start}, {len(self.actions)} actions, "
            f"{self.forward_moves} moves, {status})"
        )


def follow_actions(grid_map: GridMap, start: Pose, actions) -> tuple[np.ndarray, int, int]:
    """Apply ``actions`` from ``start`` on ``grid_map``.

    Returns:
        (poses (n + 1, 3), visited bit set, number of blocked forward moves).
    """
    row, col, heading = start.row, start.col, start.heading
    n_headings = start.n_headings
    if n_headings == 8:
        from .search import DCOL8, DROW8, can_step8
    k = grid_map.target_index((row, col))
    visited = 0 if k is None else 1 << k
    collisions = 0
    poses = [(row, col, heading)]
    for a in actions:
        if a == FORWARD:
            if n_headings == 8:  # no corner cutting (`search.can_step8`)
                nxt = (row + int(DROW8[heading]), col + int(DCOL8[heading]))
                free = can_step8(grid_map.obstacles, row, col, heading)
            else:
                nxt = (row + HEADING_DROW[heading], col + HEADING_DCOL[heading])
                free = grid_map.is_free(nxt)
            if free:
                row, col = nxt
                k = grid_map.target_index(nxt)
                if k is not None:
                    visited |= 1 << k
            else:
                collisions += 1
        elif a == LEFT:
            heading = (heading + 1) % n_headings
        elif a == RIGHT:
            heading = (heading - 1) % n_headings
        else:
            raise ValueError(f"unknown action {int(a)} (0 forward, 1 left, 2 right)")
        poses.append((row, col, heading))
    return np.array(poses, dtype=np.int64), visited, collisions


def path_from_actions(grid_map: GridMap, start: Pose, actions, planner: str = "manual") -> Path:
    """A `Path` from an explicit action list, with its outcome checked on the map."""
    if not grid_map.is_free(start.cell):
        raise ValueError(f"start cell {start.cell} is not a free cell of {grid_map.name}")
    if start.n_headings not in (N_HEADINGS, 8):
        raise ValueError(f"a pose has 4 or 8 headings, got {start.n_headings!r}")
    if start.heading not in range(start.n_headings):
        raise ValueError(f"start heading must be 0..{start.n_headings - 1}, got {start.heading!r}")
    actions = np.asarray(actions, dtype=np.int8).reshape(-1)
    poses, visited, collisions = follow_actions(grid_map, start, actions)
    failure = None
    if collisions:
        failure = f"{collisions} collision(s)"
    elif visited != (1 << grid_map.n_targets) - 1:
        missing = [i + 1 for i in range(grid_map.n_targets) if not visited >> i & 1]
        failure = f"targets {missing} not visited"
    return Path(planner, start, actions, poses, visited, collisions, failure)
