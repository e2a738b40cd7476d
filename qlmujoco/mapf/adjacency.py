"""Graphs as adjacency tuples, and breadth-first distances on them: the model of this package's
space-time planners (`space_time_astar`, `prioritized`, `cbs`).

Model (standard multi-agent path finding, MAPF). The map is a graph given as an adjacency tuple
``neighbors[node] -> tuple of nodes`` over node ids ``0 .. n-1``; one time step moves a robot to
a neighbour or keeps it where it is (waiting is always allowed). Two robots conflict when they are
in the same node at the same time (vertex conflict) or traverse the same edge in opposite
directions in the same step (swap conflict). A path is a list of nodes, entry k being the robot's
node at time ``start_time + k``; after its last entry the robot rests there (it stays in the
graph: resting robots block other robots, "goal reservations"), unless it *vanishes* there (a
robot that has finished leaves the floor). The cost of a path is its number of steps,
``len(path) - 1``, waits included; a fleet's cost is the sum of its robots' costs ("sum of
costs"). The follow rule (`reservation.FOLLOW_RULES`) says whether a robot may enter a node in
the step another robot leaves it.
"""

from __future__ import annotations

from collections import deque
from typing import Iterable, Sequence

import numpy as np

Adjacency = tuple[tuple[int, ...], ...]
"""``neighbors[node]``: the nodes one move away from ``node`` (waiting is implicit)."""

UNREACHABLE = np.iinfo(np.int64).max // 4
"""Distance of a node from which no goal can be reached."""

def goal_set(goals: int | Iterable[int]) -> frozenset[int]:
    if isinstance(goals, (int, np.integer)):
        return frozenset((int(goals),))
    out = frozenset(int(g) for g in goals)
    if not out:
        raise ValueError("goals: empty goal set")
    return out

def check_adjacency(neighbors: Sequence[Sequence[int]]) -> Adjacency:
    """``neighbors`` as a tuple of tuples, checked: ids in range, no self-loops, symmetric.

    Raises:
        ValueError: naming the first offending node.
    """
    adj = tuple(tuple(int(v) for v in row) for row in neighbors)
    n = len(adj)
    for u, row in enumerate(adj):
        for v in row:
            if not 0 <= v < n:
                raise ValueError(f"neighbors[{u}] holds {v}, not a node id in 0..{n - 1}")
            if v == u:
                raise ValueError(f"neighbors[{u}] holds {u} itself (waiting is implicit)")
            if u not in adj[v]:
                raise ValueError(f"edge {u} -> {v} has no reverse edge {v} -> {u}")
    return adj

def distances_to(neighbors: Adjacency, goals: int | Iterable[int]) -> np.ndarray:
    """Fewest moves from every node to the nearest of ``goals`` (breadth-first search from the
    goals; the graph is undirected). int64 (n,); `UNREACHABLE` where no goal can be reached."""
    dist = np.full(len(neighbors), UNREACHABLE, dtype=np.int64)
    queue = deque()
    for g in goal_set(goals):
        dist[g] = 0
        queue.append(g)
    while queue:
        u = queue.popleft()
        for v in neighbors[u]:
            if dist[v] == UNREACHABLE:
                dist[v] = dist[u] + 1
                queue.append(v)
    return dist

def check_starts(starts: Sequence[int], n_goals: int) -> None:
    """ValueError unless there is one start per goal and no two robots start in one node."""
    if len(starts) != n_goals:
        raise ValueError(f"{len(starts)} starts but {n_goals} goals")
    if len(set(starts)) != len(starts):
        raise ValueError(f"starts {list(starts)}: two robots share a node")
