"""The reservation table of space-time planning, and the follow rule.

A `ReservationTable` holds what one robot may not use: other robots' planned (node, time) cells
and moves, and the nodes they rest on from some time on (Silver 2005, "Cooperative
Pathfinding", AIIDE: the table of cooperative A*). CBS stores its constraints in the same table.

The follow rule (`FOLLOW_RULES`). Following, i.e. moving into a node that another robot leaves in
the same step, is the learned fleet executor's rule (`qlmujoco.fleet.rules` RULES 3: robots
decide one after the other in index order, so a robot sees the node of a lower-indexed robot
already vacated and that of a higher-indexed one still taken): robot a may follow robot b only if
a > b, otherwise it is a follow conflict (``follow="index"``, the default, the same rule for every
method; rotations of following robots are then impossible too). ``follow="any"`` allows following
in any order, as MAPF usually does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

@dataclass
class ReservationTable:
    """Space-time cells and moves one robot may not use (the other robots' plans, or CBS
    constraints).

    Attributes:
        vertex: {(node, t)}: the robot may not be at ``node`` at time ``t``.
        move: {(u, v, t)}: the robot may not move from ``u`` to ``v`` between ``t`` and ``t + 1``.
        resting: {node: t0}: the node is taken from time ``t0`` on, for ever (a robot resting at
            its plan's end).
    """

    vertex: set[tuple[int, int]] = field(default_factory=set)
    move: set[tuple[int, int, int]] = field(default_factory=set)
    resting: dict[int, int] = field(default_factory=dict)

    def add_path(self, path: Sequence[int], start_time: int, vanish: bool = False, follow: int = 0) -> None:
        """Reserve another robot's ``path`` (node at ``start_time + k`` = ``path[k]``) and, unless
        it ``vanish``-es at its end (a robot that has finished leaves the floor), its rest at the
        last node from the path's end on. Its moves u -> v forbid the swap v -> u.

        ``follow`` (the index rule of the module doc): +1 when the other robot has the higher
        index (the planned robot may not enter a node at t + 1 that it held at t), -1 when it has
        the lower index (the planned robot may not hold a node at t that it enters at t + 1), 0
        when following is free."""
        for k, node in enumerate(path):
            self.vertex.add((node, start_time + k))
        for k in range(len(path) - 1):
            u, v = path[k], path[k + 1]
            if u != v:
                self.move.add((v, u, start_time + k))
                if follow > 0:
                    self.vertex.add((u, start_time + k + 1))
                elif follow < 0:
                    self.vertex.add((v, start_time + k))
        if vanish:
            return
        end = path[-1]
        t_end = start_time + len(path) - 1
        self.resting[end] = min(t_end, self.resting.get(end, t_end))

    def horizon(self) -> int:
        """The last time at which a reservation starts or ends (rests count from their start, after
        which nothing changes); -1 if nothing is reserved."""
        times = [t for _, t in self.vertex] + [t for _, _, t in self.move] + list(self.resting.values())
        return max(times, default=-1)

    def last_vertex_time(self) -> dict[int, int]:
        """{node: the last time it is reserved as a vertex}."""
        last: dict[int, int] = {}
        for node, t in self.vertex:
            if t > last.get(node, -1):
                last[node] = t
        return last

FOLLOW_RULES = ("index", "any")
"""``"index"``: a robot may follow (enter a node in the step it is vacated) only a lower-indexed
robot, the learned executor's rule; ``"any"``: following is free (module doc)."""

def check_follow(follow: str) -> None:
    if follow not in FOLLOW_RULES:
        raise ValueError(f"follow must be one of {FOLLOW_RULES}, got {follow!r}")

def follow_sign(follow: str, planned: int, other: int) -> int:
    """`ReservationTable.add_path`'s ``follow`` for robot ``planned`` against robot ``other``."""
    if follow == "any":
        return 0
    return 1 if other > planned else -1
