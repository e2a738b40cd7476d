"""The centralized yardstick: space-time A*, prioritized planning and conflict-based search.

Section 3.5 of the dissertation expects that "transitioning from a decentralized to a centralized
multi-agent system could significantly improve efficiency". This module measures it: the same
task streams as the Q-learning fleet, the same queue rule for giving books to robots, but the
robots' motion planned centrally.

Model (standard multi-agent path finding, MAPF). The map is a graph given as an adjacency tuple
``neighbors[node] -> tuple of nodes`` over node ids ``0 .. n-1``; one time step moves a robot to
a neighbour or keeps it where it is (waiting is always allowed). Two robots conflict when they are
in the same node at the same time (vertex conflict) or traverse the same edge in opposite
directions in the same step (swap conflict). Following, i.e. moving into a node that another robot
leaves in the same step, is the fleet executor's rule (`rules` RULES 3: robots decide one after
the other in index order, so a robot sees the node of a lower-indexed robot already vacated and
that of a higher-indexed one still taken): robot a may follow robot b only if a > b, otherwise it
is a follow conflict (``follow="index"``, the default, the same rule for every method; rotations
of following robots are then impossible too). ``follow="any"`` allows following in any order, as
MAPF usually does; the fleet study measures what that freedom is worth. A path is a list of nodes, entry k
being the robot's node at time ``start_time + k``; after its last entry the robot rests there
(it stays in the graph: resting robots block other robots, "goal reservations").
The cost of a path is its number of steps, ``len(path) - 1``, waits included; a fleet's cost is
the sum of its robots' costs ("sum of costs").

Algorithms, each readable alone:

* `space_time_astar`: one robot's shortest path in (node, time) against a `ReservationTable`
  (Silver 2005, "Cooperative Pathfinding", AIIDE; there called hierarchical cooperative A*
  without the hierarchy: the heuristic is the exact static distance).
* `prioritized_plan`: robots planned one after the other in a fixed order, each against the
  reservations of those planned before it (Silver 2005; Erdmann and Lozano-Perez 1987).
* `cbs`: conflict-based search, optimal in sum of costs (Sharon, Stern, Felner and Sturtevant
  2015, "Conflict-based search for optimal multi-agent pathfinding", Artificial Intelligence
  219), with a time and node budget.
* `lower_bound`: one robot serving the whole book stream alone on shortest paths.
* `run_centralized`: a whole task stream, re-planning at every assignment event, with the fleet's
  queue rule.
"""

from __future__ import annotations

import heapq
import itertools
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from . import kernels
from .executor import FleetRun, run_from_positions
from .layout import Library
from .rules import MAX_FLEET_STEPS
from .tasks import CARRY, RETURN, TO_BAY, Books, Task, node_kinds

Adjacency = tuple[tuple[int, ...], ...]
"""``neighbors[node]``: the nodes one move away from ``node`` (waiting is implicit)."""

UNREACHABLE = np.iinfo(np.int64).max // 4
"""Distance of a node from which no goal can be reached."""


def _goal_set(goals: int | Iterable[int]) -> frozenset[int]:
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
    for g in _goal_set(goals):
        dist[g] = 0
        queue.append(g)
    while queue:
        u = queue.popleft()
        for v in neighbors[u]:
            if dist[v] == UNREACHABLE:
                dist[v] = dist[u] + 1
                queue.append(v)
    return dist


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
    goal_set = _goal_set(goals)
    res = reservations if reservations is not None else ReservationTable()
    if dist is None:
        dist = distances_to(neighbors, goal_set)
    if (start, start_time) in res.vertex:
        return None
    # Static pre-checks: a goal another robot rests on can never be rested on, and nodes rested on
    # from now on cut the graph for good.
    if not vanish:
        goal_set = frozenset(g for g in goal_set if g not in res.resting)
    taken_now = [v for v, t0 in res.resting.items() if t0 <= start_time]
    if goal_set.isdisjoint(_free_component(neighbors, start, taken_now)):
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
        if node in goal_set and (vanish or t > last_vertex.get(node, -1)):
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


def _check_starts(starts: Sequence[int], n_goals: int) -> None:
    if len(starts) != n_goals:
        raise ValueError(f"{len(starts)} starts but {n_goals} goals")
    if len(set(starts)) != len(starts):
        raise ValueError(f"starts {list(starts)}: two robots share a node")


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
    _check_starts(starts, len(goals))
    vanish = [False] * len(starts) if vanish is None else list(vanish)
    order = range(len(starts)) if order is None else order
    if sorted(order) != list(range(len(starts))):
        raise ValueError(f"order {list(order)} is not a permutation of 0..{len(starts) - 1}")
    _check_follow(follow)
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
                table.add_path(other, start_time, vanish[j], _follow_sign(follow, i, j))
        path = space_time_astar(neighbors, starts[i], goals[i], table, start_time=start_time, max_time=max_time,
                                vanish=vanish[i])
        if path is None:
            return None
        paths[i] = path
    return paths


FOLLOW_RULES = ("index", "any")


def _check_follow(follow: str) -> None:
    if follow not in FOLLOW_RULES:
        raise ValueError(f"follow must be one of {FOLLOW_RULES}, got {follow!r}")


def _follow_sign(follow: str, planned: int, other: int) -> int:
    """`ReservationTable.add_path`'s ``follow`` for robot ``planned`` against robot ``other``."""
    if follow == "any":
        return 0
    return 1 if other > planned else -1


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
    _check_follow(follow)
    t_begin = time.perf_counter()
    _check_starts(starts, len(goals))
    goal_sets = [_goal_set(g) for g in goals]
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


# --- the library: lower bound and whole task streams -------------------------------------------

METHODS = ("prioritized", "cbs")
"""Centralized motion planners of `run_centralized`."""


def library_adjacency(library: Library) -> Adjacency:
    """The library's move graph (channel rides included) as an `Adjacency`."""
    return check_adjacency([library.neighbours(n) for n in range(library.n_nodes)])


def _books_and_starts(library: Library, books: Books | Task, starts) -> tuple[Books, np.ndarray | None]:
    if isinstance(books, Task):
        if starts is not None:
            raise ValueError("starts: give the start nodes either in the Task or as starts=, not both")
        books, starts = books.books, books.starts
    books.check(library)
    if starts is not None:
        starts = Task(books, starts).starts  # validates: distinct
        if starts.min() < 0 or starts.max() >= library.n_nodes:
            raise ValueError(f"starts: node ids must lie in 0..{library.n_nodes - 1}")
    return books, starts


def lower_bound(library: Library, books: Books | Task, *, starts: Sequence[int] | None = None) -> int:
    """A lower bound on the total steps (summed over robots) of any method that serves ``books``
    with the queue rule (`tasks.QUEUE_RULE`), ignoring the other robots: the cheapest way to
    chain every book's shortest legs.

    Each robot serves a chain of books: start -> bay -> delivery point -> (next book's bay ->
    its delivery point ...) -> nearest bay. The queue rule gives book k < n to robot k at time 0
    (its pick-up leg starts at robot k's start node); a later book k goes to a robot that has
    just delivered an earlier book j < k, and each book j hands over to at most one next book;
    the n chains' last books are followed by return legs. So, with ``d`` the shortest-path
    distance and ``ret(j)`` the distance from book j's delivery point to the nearest bay,

        total >= sum_k d(bay_k, dp_k) + sum_{k<n} d(start_k, bay_k) + sum_j ret(j)
                 + min over matchings M of sum_{(j, k) in M} [d(dp_j, bay_k) - ret(j)],

    M pairing every book k >= n with a distinct predecessor j < k (an assignment problem, solved
    exactly by `min_cost_assignment`), plus ``d(start_i, nearest bay)`` for each robot i >= B
    that gets no book. With one robot the matching is forced (j = k - 1) and the bound is the
    exact single-robot optimum: every leg a shortest path.

    Args:
        books: the book stream; or a `tasks.Task`, whose start nodes are then used.
        starts: the robots' start nodes (n = their number). None (and a bare `Books`): one robot,
            whose first pick-up leg counts 0 (a bound for any start node).

    Returns:
        The bound in robot-steps.
    """
    books, starts = _books_and_starts(library, books, starts)
    dist = library.dist.astype(np.int64)
    bay_k = books.bay_nodes(library)
    dp_k = books.delivery_nodes(library)
    n_books = len(books)
    n = 1 if starts is None else len(starts)
    to_bay = dist[:, library.bay_nodes].min(axis=1)  # nearest bay from every node
    ret = to_bay[dp_k]
    total = int(dist[bay_k, dp_k].sum() + ret.sum())
    if starts is not None:
        total += int(sum(dist[starts[k], bay_k[k]] for k in range(min(n, n_books))))
        total += int(to_bay[starts[n_books:]].sum())
    later = list(range(n, n_books))
    if later:
        forbidden = int(dist.max() + ret.max() + 1) * n_books  # more than any whole matching
        cost = np.full((len(later), n_books), forbidden, dtype=np.int64)
        for row, k in enumerate(later):
            cost[row, :k] = dist[dp_k[:k], bay_k[k]] - ret[:k]
        total += int(cost[np.arange(len(later)), min_cost_assignment(cost)].sum())
    return total


def min_cost_assignment(cost: np.ndarray) -> np.ndarray:
    """Columns assigned to the rows of ``cost`` (rows <= columns), each column at most once,
    minimising the summed cost: the Hungarian method with potentials, O(rows^2 cols) (Kuhn 1955;
    Munkres 1957; here the shortest augmenting path form of Jonker and Volgenant 1987).

    Returns:
        int (rows,), the column of each row.
    """
    cost = np.asarray(cost, dtype=np.float64)
    n_rows, n_cols = cost.shape
    if n_rows > n_cols:
        raise ValueError(f"cost has {n_rows} rows but only {n_cols} columns")
    u = np.zeros(n_rows + 1)
    v = np.zeros(n_cols + 1)
    owner = np.zeros(n_cols + 1, dtype=np.int64)  # owner[j]: row (1-based) holding column j; 0 free
    way = np.zeros(n_cols + 1, dtype=np.int64)
    for row in range(1, n_rows + 1):
        owner[0] = row
        j0 = 0
        low = np.full(n_cols + 1, np.inf)
        used = np.zeros(n_cols + 1, dtype=bool)
        while True:
            used[j0] = True
            i0 = owner[j0]
            reduced = cost[i0 - 1] - u[i0] - v[1:]
            free = ~used[1:]
            better = free & (reduced < low[1:])
            low[1:][better] = reduced[better]
            way[1:][better] = j0
            j1 = int(np.argmin(np.where(free, low[1:], np.inf))) + 1
            delta = low[j1]
            u[owner[used]] += delta
            v[used] -= delta
            low[~used] -= delta
            j0 = j1
            if owner[j0] == 0:
                break
        while j0:
            j1 = way[j0]
            owner[j0] = owner[j1]
            j0 = j1
    out = np.empty(n_rows, dtype=np.int64)
    for j in range(1, n_cols + 1):
        if owner[j]:
            out[owner[j] - 1] = j - 1
    return out


@dataclass(frozen=True)
class PlanStats:
    """How the planner of one `run_centralized` run went.

    Attributes:
        events: times at which at least one robot had an event (pick-up, delivery, finish) or
            the start; each is one task-assignment event that re-plans.
        cbs_calls: joint CBS searches started (method "cbs").
        cbs_fallbacks: of them, those that did not solve within the budget (or were infeasible)
            and fell back to prioritized planning.
        cbs_seconds: wall time in CBS, s.
        astar_calls: single-robot space-time A* calls (prioritized planning, fallbacks, retries).
        stalled: times a robot found no path for its leg (it stepped aside to a node no other
            robot is bound for, or kept its plan, and tried again when other plans changed), or
            was sent aside by the CBS goal rule.
        seconds: wall time of the whole run, s.
    """

    events: int = 0
    cbs_calls: int = 0
    cbs_fallbacks: int = 0
    cbs_seconds: float = 0.0
    astar_calls: int = 0
    stalled: int = 0
    seconds: float = 0.0


@dataclass(frozen=True, eq=False)
class CentralizedRun:
    """`run_centralized`'s `executor.FleetRun` plus the planner's `PlanStats`."""

    run: FleetRun
    stats: PlanStats


class _FleetPlanner:
    """The state of one `run_centralized` run: the queue-rule arrays of `kernels` (the same
    functions decide events as in the fleet executor), each robot's current plan, and the
    planners. Invariant: the active robots' plans (each robot resting at its plan's end, unless
    the plan is a return leg that ends with the robot leaving) never conflict. Every plan is made
    against all the other plans, so a robot that finds no new path can keep its old one."""

    def __init__(self, library: Library, books: Books, starts: np.ndarray, method: str, budget_s, max_nodes,
                 max_steps: int, handover: str = "ours", follow: str = "index"):
        self.library = library
        self.adj = library_adjacency(library)
        self.method, self.budget_s, self.max_nodes, self.max_steps = method, budget_s, max_nodes, max_steps
        n = len(starts)
        self.pos = np.array(starts, dtype=np.int64)
        self.p, self.d, self.stage, self.active, self.qptr = kernels.queue_state(n)
        self.book_bay, self.book_dp = books.bay.copy(), books.delivery.copy()
        self.bay_nodes, self.dp_nodes = library.bay_nodes, library.delivery_nodes
        self.kind = node_kinds(library, handover)
        self.follow = follow
        # plans[i] = (t0, path, vanish): node at time t0 + k is path[k]; None once done.
        self.plans: list[tuple[int, list[int], bool] | None] = [(0, [int(s)], False) for s in starts]
        self.version = 0  # bumped whenever a plan changes or a robot leaves
        self.stalled: dict[int, int] = {}  # robot -> version at its last failed attempt
        self._dist: dict[frozenset, np.ndarray] = {}
        self.counts = dict(events=0, cbs_calls=0, cbs_fallbacks=0, cbs_seconds=0.0, astar_calls=0, stalled=0)

    # -- queue rule ----------------------------------------------------------------------------
    def start(self) -> None:
        kernels.start_robots(self.pos, self.p, self.d, self.stage, self.active, self.qptr, self.book_bay,
                             self.book_dp, self.bay_nodes, self.dp_nodes, self.kind)
        for i in np.flatnonzero(~self.active):
            self.plans[i] = None

    def events(self) -> list[int]:
        """Apply the queue rule to every active robot in index order; robots with an event."""
        out = []
        for i in range(len(self.pos)):
            if self.active[i]:
                event = kernels.apply_event(i, self.pos, self.stage, self.p, self.d, self.active, self.qptr,
                                            self.book_bay, self.book_dp, self.bay_nodes, self.dp_nodes, self.kind)
                if event != kernels.NO_EVENT:
                    out.append(i)
                if event == kernels.FINISH:
                    self.plans[i] = None
                    self.stalled.pop(i, None)
                    self.version += 1
        return out

    def goal(self, i: int) -> tuple[frozenset[int], bool]:
        """(goal nodes, vanish) of robot i's stage: its bay, its delivery point, or any bay (and
        it leaves the floor there)."""
        if self.stage[i] == TO_BAY:
            return frozenset((int(self.bay_nodes[self.p[i]]),)), False
        if self.stage[i] == CARRY:
            return frozenset((int(self.dp_nodes[self.d[i]]),)), False
        if self.stage[i] == RETURN:
            return frozenset(int(b) for b in self.bay_nodes), True
        raise AssertionError(f"robot {i} is done")

    def dist(self, goals: frozenset[int]) -> np.ndarray:
        out = self._dist.get(goals)
        if out is None:
            out = self.library.dist[:, sorted(goals)].min(axis=1).astype(np.int64)
            out[out < 0] = UNREACHABLE
            self._dist[goals] = out
        return out

    # -- plans ---------------------------------------------------------------------------------
    def at(self, i: int, t: int) -> int:
        t0, path, _ = self.plans[i]
        return path[min(t - t0, len(path) - 1)]

    def others(self, i: int, t: int) -> ReservationTable:
        """Reservations of every active robot but i, their plans from time t on."""
        table = ReservationTable()
        for j, plan in enumerate(self.plans):
            if j == i or plan is None:
                continue
            t0, path, vanish = plan
            table.add_path(path[min(t - t0, len(path) - 1):], t, vanish, _follow_sign(self.follow, i, j))
        return table

    def plan_alone(self, i: int, t: int) -> bool:
        """Prioritized step: robot i's next leg against all the others' plans (Silver 2005).

        If there is none (typically its goal is where another robot waits), the robot steps aside
        instead: to the nearest node it can rest on that is no other robot's goal (usually where
        it stands), as token passing parks robots off the others' task endpoints (Ma et al.
        2017). It then counts as stalled and tries again when another plan changes. If even that
        fails it keeps its old plan. Returns whether the leg was planned."""
        goals, vanish = self.goal(i)
        others = self.others(i, t)
        start = int(self.pos[i])
        self.counts["astar_calls"] += 1
        path = space_time_astar(self.adj, start, goals, others, start_time=t, max_time=self.max_steps,
                                dist=self.dist(goals), vanish=vanish)
        if path is not None:
            self._set_plan(i, t, path, vanish)
            self.stalled.pop(i, None)
            return True
        if i not in self.stalled:
            self.counts["stalled"] += 1
        aside = frozenset(range(self.library.n_nodes)) - self.goal_nodes(exclude=i)
        self.counts["astar_calls"] += 1
        path = space_time_astar(self.adj, start, aside, others, start_time=t, max_time=self.max_steps,
                                dist=self.dist(aside))
        if path is not None:
            self._set_plan(i, t, path, False)
        self.stalled[i] = self.version
        return False

    def goal_nodes(self, exclude: int = -1) -> frozenset[int]:
        """The bays and delivery points that active robots (but ``exclude``) are bound for."""
        out = set()
        for j in np.flatnonzero(self.active):
            if j != exclude and self.stage[j] != RETURN:
                out |= self.goal(int(j))[0]
        return frozenset(out)

    def _set_plan(self, i: int, t: int, path: list[int], vanish: bool) -> None:
        """Adopt a plan; the version changes only if the robot's motion does."""
        old = self.plans[i]
        if old is not None:
            t0, old_path, old_vanish = old
            if old_vanish == vanish and old_path[min(t - t0, len(old_path) - 1):] == path:
                return
        self.plans[i] = (t, path, vanish)
        self.version += 1

    def retry_stalled(self, t: int) -> None:
        """Robots without a path try again, in index order, if some plan changed since their last
        attempt."""
        for i in sorted(self.stalled):
            if self.stalled.get(i, self.version) < self.version:
                self.plan_alone(i, t)

    def replan(self, t: int, robots: list[int]) -> None:
        """Re-plan at an assignment event of ``robots`` (time t)."""
        self.counts["events"] += 1
        if self.method == "cbs" and self.plan_jointly(t):
            return
        for i in robots:
            self.plan_alone(i, t)
        self.retry_stalled(t)

    def plan_jointly(self, t: int) -> bool:
        """CBS over all active robots from where they stand; False (plans unchanged) if it did not
        finish within the budget. Two robots bound for the same bay or delivery point cannot both
        rest there: the one nearer to it (then the lower index) keeps it, the others may rest on
        any node nobody else is bound for, normally where they stand, until a later event."""
        robots = [int(i) for i in np.flatnonzero(self.active)]
        goals, vanish = zip(*(self.goal(i) for i in robots))
        goals = list(goals)
        claimed: dict[int, int] = {}
        by_distance = sorted(range(len(robots)), key=lambda k: (int(self.dist(goals[k])[self.pos[robots[k]]]), k))
        for k in by_distance:
            if not vanish[k]:
                claimed.setdefault(next(iter(goals[k])), k)
        losers = [k for k in range(len(robots)) if not vanish[k] and claimed[next(iter(goals[k]))] != k]
        if losers:
            free = frozenset(range(self.library.n_nodes)) - frozenset(claimed)
            for k in losers:
                goals[k] = free
        self.counts["cbs_calls"] += 1
        result = cbs(self.adj, [int(self.pos[i]) for i in robots], goals, start_time=t, budget_s=self.budget_s,
                     max_nodes=self.max_nodes, vanish=vanish, follow=self.follow)
        self.counts["cbs_seconds"] += result.seconds
        if result.status != "solved":
            self.counts["cbs_fallbacks"] += 1
            return False
        for k, (i, path) in enumerate(zip(robots, result.paths)):
            self._set_plan(i, t, path, vanish[k])
        self.counts["stalled"] += sum(1 for k in losers if robots[k] not in self.stalled)
        self.stalled = {robots[k]: self.version for k in losers}
        return True


def run_centralized_detailed(
    library: Library,
    books: Books | Task,
    n_robots: int,
    method: str,
    *,
    budget_s: float | None,
    max_steps: int = MAX_FLEET_STEPS,
    starts: Sequence[int] | None = None,
    max_nodes: int | None = None,
    handover: str = "ours",
    follow: str = "index",
) -> CentralizedRun:
    """`run_centralized` with the planner's `PlanStats`."""
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not (isinstance(max_steps, (int, np.integer)) and max_steps >= 1):
        raise ValueError(f"max_steps must be a positive integer, got {max_steps!r}")
    if budget_s is not None and not budget_s > 0:
        raise ValueError(f"budget_s must be positive or None, got {budget_s}")
    books, starts = _books_and_starts(library, books, starts)
    if starts is None:
        raise ValueError("starts: give the robots' start nodes (a Task, or starts=)")
    if len(starts) != n_robots:
        raise ValueError(f"n_robots is {n_robots} but {len(starts)} start nodes were given")
    t_begin = time.perf_counter()
    _check_follow(follow)
    fleet = _FleetPlanner(library, books, starts, method, budget_s, max_nodes, int(max_steps), handover, follow)
    fleet.start()
    positions = [fleet.pos.copy()]
    t = 0
    if fleet.active.any():
        fleet.replan(0, [int(i) for i in np.flatnonzero(fleet.active)])
    while fleet.active.any() and t < max_steps:
        t += 1
        for i in np.flatnonzero(fleet.active):
            fleet.pos[i] = fleet.at(i, t)
        positions.append(fleet.pos.copy())
        moved = fleet.events()
        if not fleet.active.any():
            break
        if moved:
            fleet.replan(t, [i for i in moved if fleet.active[i]])
        elif fleet.stalled:
            fleet.retry_stalled(t)
    failure = "" if not fleet.active.any() else f"step cap: not finished within {max_steps} steps"
    run = run_from_positions(library, books, np.array(positions), max_steps=max_steps, failure=failure,
                             handover=handover, follow=follow)
    stats = PlanStats(**fleet.counts, seconds=time.perf_counter() - t_begin)
    return CentralizedRun(run, stats)


def run_centralized(
    library: Library,
    books: Books | Task,
    n_robots: int,
    method: str,
    *,
    budget_s: float | None,
    max_steps: int = MAX_FLEET_STEPS,
    starts: Sequence[int] | None = None,
    max_nodes: int | None = None,
    handover: str = "ours",
    follow: str = "index",
) -> FleetRun:
    """Serve a book stream with centrally planned motion and the fleet's queue rule.

    Books go to robots by `tasks.QUEUE_RULE`, applied by the same `kernels` functions as in the
    fleet executor, and the trajectory is scored by `executor.run_from_positions`: the comparison
    with the Q-learning fleet is of motion only. Every event (the start, a pick-up, a delivery
    with the next book handed out, a robot finishing) is an assignment event and re-plans:

    * ``"prioritized"``: each robot with an event, in index order, plans its next leg with
      `space_time_astar` against all the other robots' remaining plans, each resting at its
      plan's end (the online form of prioritized planning, Silver 2005; the rest reservations
      follow token passing, Ma, Li, Kumar and Koenig 2017, "Lifelong multi-agent path finding for
      online pickup and delivery tasks", AAMAS). Since every plan respects every other plan
      and its rest, a robot that finds no path can keep the one it has: it waits at its end and
      tries again whenever another plan changes. Then every such waiting robot tries again.
    * ``"cbs"``: all active robots re-planned jointly by `cbs` (optimal sum of costs for the
      robots' current legs) within ``budget_s`` / ``max_nodes``; if it does not finish, the
      prioritized step above instead (a *fallback*, counted in `PlanStats`).

    A leg ends on the robot's goal, where it must be able to rest (a bay, a delivery point), or,
    for the return leg, on any bay, where it leaves the floor (`tasks.QUEUE_RULE`). Plans are
    per leg: the next leg is planned when the event happens.

    Args:
        library: the map.
        books: the book stream (`tasks.Books`), or a `tasks.Task` (books and start nodes).
        n_robots: fleet size; must equal the number of start nodes.
        method: "prioritized" or "cbs".
        budget_s: CBS wall-time budget per assignment event, s (None: none). A wall-clock budget
            depends on the machine and its load, so the fallback count may vary between runs;
            ``max_nodes`` gives a reproducible budget.
        max_steps: step cap; a run not finished by then fails.
        starts: the start nodes when ``books`` is a bare `Books`.
        max_nodes: CBS budget in high-level expansions per event (None: none).
        handover: the queue rule's hand-over (`tasks.HANDOVER_RULES`); a hand-over on floor 0
            (the authors' rule) is an assignment event like the others.
        follow: the follow rule (module doc): ``"index"`` (default) the fleet executor's, checked
            by `executor.run_from_positions`; ``"any"`` lets robots follow in any order.

    Returns:
        An `executor.FleetRun`; it never hangs: the loop stops at ``max_steps``.
    """
    return run_centralized_detailed(library, books, n_robots, method, budget_s=budget_s, max_steps=max_steps,
                                    starts=starts, max_nodes=max_nodes, handover=handover, follow=follow).run


def main(argv: list[str] | None = None) -> int:
    """``python -m qlmujoco.fleet.centralized``: the planners on the evaluation task streams."""
    import argparse

    from .layout import load_library
    from .tasks import evaluation_tasks

    parser = argparse.ArgumentParser(prog="python -m qlmujoco.fleet.centralized",
                                     description="Prioritized planning and CBS on the library's task streams.")
    parser.add_argument("--library", default="library_2floor", help="library file or shipped name")
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 16])
    parser.add_argument("--runs", type=int, default=100, help="task streams per fleet size")
    parser.add_argument("--books", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--max-nodes", type=int, default=50, help="CBS expansions per event (reproducible)")
    parser.add_argument("--budget-s", type=float, default=None, help="CBS wall-time budget per event, s")
    parser.add_argument("--follow", choices=FOLLOW_RULES, default="index",
                        help="robots follow only a lower index, as the learned executor's (default), or any")
    args = parser.parse_args(argv)
    try:
        library = load_library(args.library)
    except ValueError as exc:  # MapError: missing, a folder, unreadable, malformed, over the memory budget
        parser.error(f"--library: {exc}")
    print(f"{'robots':>6} {'method':>11} {'success':>8} {'steps/robot':>11} {'total':>7} {'bound':>7} "
          f"{'fallbacks':>9} {'s/run':>6}")
    for n in args.robots:
        task_list = evaluation_tasks(library, n, args.runs, args.books, args.seed)
        bound = np.mean([lower_bound(library, t) for t in task_list])
        for method in args.methods:
            out = [run_centralized_detailed(library, t, n, method, budget_s=args.budget_s, max_nodes=args.max_nodes,
                                            follow=args.follow)
                   for t in task_list]
            ok = [o.run for o in out if o.run.success]
            calls = sum(o.stats.cbs_calls for o in out)
            fallbacks = f"{sum(o.stats.cbs_fallbacks for o in out) / calls:9.1%}" if calls else f"{'-':>9}"
            steps = np.mean([r.mean_steps for r in ok]) if ok else float("nan")
            total = np.mean([r.total_steps for r in ok]) if ok else float("nan")
            print(f"{n:6d} {method:>11} {len(ok) / len(out):8.0%} {steps:11.2f} {total:7.1f} {bound:7.1f} "
                  f"{fallbacks} {np.mean([o.stats.seconds for o in out]):6.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
