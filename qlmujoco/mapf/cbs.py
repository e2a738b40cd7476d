"""Conflict-based search, optimal in sum of costs (Sharon, Stern, Felner and Sturtevant 2015,
"Conflict-based search for optimal multi-agent pathfinding", Artificial Intelligence 219, 40-66),
with a time and a node budget.
"""

from __future__ import annotations

import heapq
import itertools
import time
from dataclasses import dataclass
from typing import Iterable, Sequence

from .adjacency import Adjacency, check_starts, distances_to, goal_set
from .conflicts import count_conflicts, first_conflict, sum_of_costs
from .reservation import ReservationTable, check_follow
from .space_time_astar import space_time_astar

@dataclass(frozen=True)
class CBSResult:
    """Outcome of `cbs`.

    Attributes:
        paths: one conflict-free path per robot (all starting at the same time), minimal in sum of
            costs; None unless ``status == "solved"``.
        status: "solved", "budget" (time or node budget spent first) or "infeasible" (the search
            space is exhausted, or two robots must rest at the same single goal).
        expanded: high-level nodes expanded.
        seconds: wall time spent, s.
    """

    paths: list[list[int]] | None
    status: str
    expanded: int
    seconds: float

    @property
    def cost(self) -> int | None:
        return None if self.paths is None else sum_of_costs(self.paths)

def _constraint_table(constraints: frozenset) -> ReservationTable:
    table = ReservationTable()
    for c in constraints:
        if len(c) == 2:
            table.vertex.add(c)
        else:
            table.move.add(c)
    return table

def cbs(
    neighbors: Adjacency,
    starts: Sequence[int],
    goals: Sequence[int | Iterable[int]],
    *,
    start_time: int = 0,
    budget_s: float | None = 1.0,
    max_nodes: int | None = None,
    vanish: Sequence[bool] | None = None,
    follow: str = "index",
) -> CBSResult:
    """Conflict-based search (Sharon, Stern, Felner and Sturtevant 2015, "Conflict-based search for
    optimal multi-agent pathfinding", Artificial Intelligence 219, 40-66), minimising the sum of
    costs.

    High level: a best-first search over constraint trees. A node holds per-robot constraints
    ("robot i may not be at node v at time t", "robot i may not move u -> v between t and
    t + 1"), one shortest path per robot consistent with its own constraints (low level:
    `space_time_astar` with the constraints as reservations) and their sum of costs. Expand the
    cheapest node (ties: fewer conflicts, then first created); if its paths have no conflict they
    are optimal; else take the first conflict (`first_conflict`) and make two children, each
    forbidding the conflict to one of the two robots. Robots rest at their goals, so a robot that
    passes a rested goal later conflicts with the resting robot, and the child that constrains the
    resting one makes it arrive later.

    Args:
        starts, goals: as in `prioritized_plan` (distinct starts).
        start_time: time of the paths' first entries (constraints are in absolute time).
        budget_s: wall-time budget, s; None: none. A wall-clock budget makes the outcome depend on
            the machine and its load; give ``max_nodes`` for a reproducible one.
        max_nodes: budget of high-level expansions; None: none.
        vanish: per robot, whether it leaves the graph at its goal (then it rests nowhere).
        follow: the follow rule (module doc): ``"index"`` splits a follow conflict (robot a < b
            entering at t + 1 the node b held at t) into "a not there at t + 1" and "b not there
            at t"; ``"any"`` allows following.

    Returns:
        A `CBSResult`.
    """
    check_follow(follow)
    t_begin = time.perf_counter()
    check_starts(starts, len(goals))
    goal_sets = [goal_set(g) for g in goals]
    vanish = [False] * len(starts) if vanish is None else [bool(v) for v in vanish]
    singles = [next(iter(g)) for g, v in zip(goal_sets, vanish) if len(g) == 1 and not v]
    if len(set(singles)) != len(singles):
        return CBSResult(None, "infeasible", 0, time.perf_counter() - t_begin)
    dists = [distances_to(neighbors, g) for g in goal_sets]
    n = len(starts)
    no_constraints = frozenset()

    def plan(i: int, constraints: frozenset) -> list[int] | None:
        return space_time_astar(neighbors, starts[i], goal_sets[i], _constraint_table(constraints),
                                start_time=start_time, dist=dists[i], vanish=vanish[i])

    root_paths = [plan(i, no_constraints) for i in range(n)]
    if any(p is None for p in root_paths):
        return CBSResult(None, "infeasible", 0, time.perf_counter() - t_begin)
    counter = itertools.count()
    open_heap = [(sum_of_costs(root_paths), count_conflicts(root_paths, vanish, follow), next(counter),
                  (no_constraints,) * n, root_paths)]
    expanded = 0
    while open_heap:
        if budget_s is not None and time.perf_counter() - t_begin > budget_s:
            return CBSResult(None, "budget", expanded, time.perf_counter() - t_begin)
        if max_nodes is not None and expanded >= max_nodes:
            return CBSResult(None, "budget", expanded, time.perf_counter() - t_begin)
        cost, _, _, constraints, paths = heapq.heappop(open_heap)
        expanded += 1
        conflict = first_conflict(paths, vanish, follow)
        if conflict is None:
            return CBSResult(paths, "solved", expanded, time.perf_counter() - t_begin)
        if conflict[0] == "vertex":
            _, a, b, node, t = conflict
            splits = ((a, (node, start_time + t)), (b, (node, start_time + t)))
        elif conflict[0] == "follow":
            _, a, b, node, t = conflict
            splits = ((a, (node, start_time + t + 1)), (b, (node, start_time + t)))
        else:
            _, a, b, u, v, t = conflict
            splits = ((a, (u, v, start_time + t)), (b, (v, u, start_time + t)))
        for agent, constraint in splits:
            child = list(constraints)
            child[agent] = constraints[agent] | {constraint}
            path = plan(agent, child[agent])
            if path is None:
                continue
            child_paths = list(paths)
            child_paths[agent] = path
            heapq.heappush(open_heap, (sum_of_costs(child_paths), count_conflicts(child_paths, vanish, follow),
                                       next(counter), tuple(child), child_paths))
    return CBSResult(None, "infeasible", expanded, time.perf_counter() - t_begin)
