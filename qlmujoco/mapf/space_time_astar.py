"""Space-time A*: one robot's shortest path in (node, time) among reserved cells and moves.

Silver 2005, "Cooperative Pathfinding", AIIDE (there called hierarchical cooperative A* without
the hierarchy: the heuristic is the exact static distance). The graph model is `adjacency`'s,
the reservations `reservation.ReservationTable`.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from typing import Iterable

import numpy as np

from .adjacency import UNREACHABLE, Adjacency, distances_to, goal_set
from .reservation import ReservationTable

def _free_component(neighbors: Adjacency, start: int, blocked: Iterable[int]) -> set[int]:
    """Nodes reachable from ``start`` without entering ``blocked`` nodes (static check)."""
    blocked = set(blocked) - {start}
    seen, queue = {start}, deque([start])
    while queue:
        u = queue.popleft()
        for v in neighbors[u]:
            if v not in seen and v not in blocked:
                seen.add(v)
                queue.append(v)
    return seen

def space_time_astar(
    neighbors: Adjacency,
    start: int,
    goals: int | Iterable[int],
    reservations: ReservationTable | None = None,
    *,
    start_time: int = 0,
    max_time: int | None = None,
    dist: np.ndarray | None = None,
    vanish: bool = False,
) -> list[int] | None:
    """Shortest path from ``start`` at ``start_time`` to a node of ``goals`` where the robot can
    then rest for ever, avoiding ``reservations``; waits allowed. Silver 2005, "Cooperative
    Pathfinding": A* in space-time with the static distance as heuristic.

    Search state (node, t); each step costs 1 (moving or waiting). A node of ``goals`` is accepted
    at time t only if the robot may stay there from t on: no vertex reservation of that node at t
    or later and no other robot resting there. Beyond the reservations' horizon ``T`` the problem
    no longer changes with time, so all states with t > T at the same node are one state: the
    search always ends, and proves "no path" by exhausting at most n * (T + 2) states.

    Args:
        neighbors: the graph.
        start: the robot's node at ``start_time``; it must not be reserved then.
        goals: one goal node or several (the robot goes to whichever it reaches first).
        reservations: what the robot must avoid; None: nothing.
        start_time: time of the path's first entry.
        max_time: latest arrival time accepted; None: no limit.
        dist: `distances_to(neighbors, goals)` if already computed.
        vanish: the robot leaves the graph on reaching a goal (a finished robot leaving the
            floor): a goal is accepted as soon as the robot can enter it.

    Returns:
        The path, ``path[0] == start``, ending at a goal; None if there is none.
    """
    targets = goal_set(goals)
    res = reservations if reservations is not None else ReservationTable()
    if dist is None:
        dist = distances_to(neighbors, targets)
    if (start, start_time) in res.vertex:
        return None
    # Static pre-checks: a goal another robot rests on can never be rested on, and nodes rested on
    # from now on cut the graph for good.
    if not vanish:
        targets = frozenset(g for g in targets if g not in res.resting)
    taken_now = [v for v, t0 in res.resting.items() if t0 <= start_time]
    if targets.isdisjoint(_free_component(neighbors, start, taken_now)):
        return None
    horizon = max(res.horizon(), start_time)
    last_vertex = res.last_vertex_time()
    resting, vertex, move = res.resting, res.vertex, res.move

    def key(node: int, t: int) -> tuple[int, int]:
        return node, min(t, horizon + 1)

    h0 = int(dist[start])
    if h0 >= UNREACHABLE:
        return None
    counter = itertools.count()
    k0 = key(start, start_time)
    best = {k0: start_time}  # earliest time found per state key
    parent: dict[tuple[int, int], tuple[int, int] | None] = {k0: None}
    closed: set[tuple[int, int]] = set()
    # (f, -t, tie, node, t): among equal f, deeper states first (they are nearer a goal).
    open_heap = [(start_time + h0, -start_time, next(counter), start, start_time)]
    while open_heap:
        _, _, _, node, t = heapq.heappop(open_heap)
        k = key(node, t)
        if k in closed or t > best[k]:
            continue
        closed.add(k)
        if node in targets and (vanish or t > last_vertex.get(node, -1)):
            return _unwind(parent, k)
        if max_time is not None and t >= max_time:
            continue
        t1 = t + 1
        for nxt in (node,) + neighbors[node]:
            if (nxt, t1) in vertex or (node, nxt, t) in move:
                continue
            t_rest = resting.get(nxt)
            if t_rest is not None and t_rest <= t1:
                continue
            h = int(dist[nxt])
            if h >= UNREACHABLE:
                continue
            k1 = key(nxt, t1)
            if k1 in closed or best.get(k1, UNREACHABLE) <= t1:
                continue
            best[k1] = t1
            parent[k1] = k
            heapq.heappush(open_heap, (t1 + h, -t1, next(counter), nxt, t1))
    return None

def _unwind(parent: dict, k: tuple[int, int]) -> list[int]:
    """The nodes of the path that ends in state key ``k`` (each parent link is one time step)."""
    nodes = []
    while k is not None:
        nodes.append(k[0])
        k = parent[k]
    nodes.reverse()
    return nodes
