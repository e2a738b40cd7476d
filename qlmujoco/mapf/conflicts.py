"""Conflicts between the paths of several robots: the first one (CBS splits on it), their number
(CBS's tie-break) and the sum of costs.

Paths start at the same time; a robot rests at its last node after its path ends unless it
vanishes there (`adjacency`'s model). Conflicts: vertex (two robots in one node at one time),
swap (two robots traversing one edge in opposite directions in one step) and, under
``follow="index"`` (`reservation.FOLLOW_RULES`), follow (a robot entering at t + 1 the node a
higher-indexed robot held at t).
"""

from __future__ import annotations

from typing import Sequence

def first_conflict(paths: Sequence[Sequence[int]], vanish: Sequence[bool] | None = None,
                   follow: str = "index") -> tuple | None:
    """The earliest conflict between paths that start at the same time (each robot resting at its
    last node after its path ends, unless ``vanish[i]``: then it has left), or None. Path index =
    robot index.

    Returns:
        ``("vertex", a, b, node, t)``: robots a < b both at ``node`` at time t (relative to the
        paths' start); or ``("swap", a, b, u, v, t)``: a moves u -> v while b moves v -> u between
        t and t + 1; or, with ``follow="index"``, ``("follow", a, b, node, t)``: robot a < b enters
        ``node`` at t + 1 that robot b held at t. Vertex conflicts at time t come before swaps and
        follows between t and t + 1.
    """
    n = len(paths)
    if n < 2:
        return None
    length = max(len(p) for p in paths)
    at = _presence(paths, vanish)
    for t in range(length):
        seen: dict[int, int] = {}
        for i in range(n):
            node = at(i, t)
            if node < 0:
                continue
            if node in seen:
                return ("vertex", seen[node], i, node, t)
            seen[node] = i
        if t + 1 < length:
            moves = {}
            for i in range(n):
                u, v = at(i, t), at(i, t + 1)
                if u != v and v >= 0:
                    moves[(u, v)] = i
            for (u, v), i in moves.items():
                j = moves.get((v, u))
                if j is not None and i < j:
                    return ("swap", i, j, u, v, t)
            if follow == "index":
                conflict = _first_follow(at, n, t)
                if conflict is not None:
                    return conflict
    return None

def _first_follow(at, n: int, t: int) -> tuple | None:
    """A robot a entering at t + 1 a node that a robot b > a held at t and is still on the floor
    at t + 1 (the index rule; a robot that vanished at t has left before the step)."""
    held = {}
    for i in range(n):
        node = at(i, t)
        if node >= 0 and at(i, t + 1) >= 0:
            held[node] = i
    for a in range(n):
        u, v = at(a, t), at(a, t + 1)
        if v >= 0 and u != v and held.get(v, -1) > a:
            return ("follow", a, held[v], v, t)
    return None

def _presence(paths: Sequence[Sequence[int]], vanish: Sequence[bool] | None):
    """``at(i, t)``: robot i's node at time t (its last node after its path ends), -1 once a
    vanishing robot has left."""
    gone = [False] * len(paths) if vanish is None else [bool(v) for v in vanish]

    def at(i: int, t: int) -> int:
        p = paths[i]
        if t < len(p):
            return p[t]
        return -1 if gone[i] else p[-1]

    return at

def count_conflicts(paths: Sequence[Sequence[int]], vanish: Sequence[bool] | None = None,
                    follow: str = "index") -> int:
    """Number of (robot pair, time) vertex, swap and (``follow="index"``) follow conflicts among
    ``paths`` (CBS tie-break)."""
    length = max((len(p) for p in paths), default=0)
    at = _presence(paths, vanish)
    total = 0
    for t in range(length):
        nodes = [v for v in (at(i, t) for i in range(len(paths))) if v >= 0]
        total += len(nodes) - len(set(nodes))
        if t + 1 < length:
            pairs = [(at(i, t), at(i, t + 1)) for i in range(len(paths))]
            moves = {(u, v) for u, v in pairs if u != v and v >= 0}
            total += sum(1 for u, v in moves if (v, u) in moves) // 2
            if follow == "index":
                held = {u: i for i, (u, v) in enumerate(pairs) if u >= 0 and v >= 0}
                total += sum(1 for a, (u, v) in enumerate(pairs) if v >= 0 and u != v and held.get(v, -1) > a)
    return total

def sum_of_costs(paths: Sequence[Sequence[int]]) -> int:
    """Sum over robots of ``len(path) - 1``: the steps until each rests at its goal."""
    return sum(len(p) - 1 for p in paths)
