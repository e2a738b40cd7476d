"""Prioritized planning: robots planned one after the other, each against the paths of those
planned before it (Silver 2005, "Cooperative Pathfinding", AIIDE; Erdmann and Lozano-Perez 1987,
"On multiple moving objects", Algorithmica 2).
"""

from __future__ import annotations

from typing import Iterable, Sequence

from .adjacency import Adjacency, check_starts
from .reservation import ReservationTable, check_follow, follow_sign
from .space_time_astar import space_time_astar

def prioritized_plan(
    neighbors: Adjacency,
    starts: Sequence[int],
    goals: Sequence[int | Iterable[int]],
    *,
    order: Sequence[int] | None = None,
    start_time: int = 0,
    reservations: ReservationTable | None = None,
    max_time: int | None = None,
    vanish: Sequence[bool] | None = None,
    follow: str = "index",
) -> list[list[int]] | None:
    """Prioritized planning (Silver 2005, "Cooperative Pathfinding"; Erdmann and Lozano-Perez
    1987): robots are planned one at a time with `space_time_astar`, each against the paths of
    the robots planned before it (and their rests at their goals), with the follow rule
    ``follow`` (module doc). Fast, not complete: a robot planned early can wall in one planned
    later, and the result depends on the order.

    Args:
        starts: node of each robot at ``start_time``.
        goals: goal node (or set of nodes) of each robot.
        order: robot indices in planning order; default 0, 1, 2, ... (robot index order).
        reservations: reserved before any robot is planned (e.g. robots that are not re-planned);
            copied, not changed.
        max_time: latest arrival accepted (see `space_time_astar`).
        vanish: per robot, whether it leaves the graph at its goal; default: none does.

    Returns:
        One path per robot (in robot index order, each starting at ``start_time``), or None if
        some robot finds no path.
    """
    check_starts(starts, len(goals))
    vanish = [False] * len(starts) if vanish is None else list(vanish)
    order = range(len(starts)) if order is None else order
    if sorted(order) != list(range(len(starts))):
        raise ValueError(f"order {list(order)} is not a permutation of 0..{len(starts) - 1}")
    check_follow(follow)
    paths: list[list[int] | None] = [None] * len(starts)
    for i in order:
        table = ReservationTable()
        if reservations is not None:
            table.vertex |= reservations.vertex
            table.move |= reservations.move
            table.resting.update(reservations.resting)
        # Robots not yet planned stand at their starts at start_time.
        table.vertex |= {(s, start_time) for j, s in enumerate(starts) if j != i and paths[j] is None}
        for j, other in enumerate(paths):
            if other is not None:
                table.add_path(other, start_time, vanish[j], follow_sign(follow, i, j))
        path = space_time_astar(neighbors, starts[i], goals[i], table, start_time=start_time, max_time=max_time,
                                vanish=vanish[i])
        if path is None:
            return None
        paths[i] = path
    return paths
