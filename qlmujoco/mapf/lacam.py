"""LaCAM: a depth-first search over configurations whose successors PIBT generates, complete.

Okumura, "LaCAM: Search-Based Algorithm for Quick Multi-Agent Pathfinding", AAAI 2023,
Algorithm 1 and 2. A high-level node is a configuration (every robot's cell, and heading in the
rotation model) with a lazily grown tree of low-level constraints: a constraint fixes the next
state of the first k robots in the node's priority order (k = its depth; each child adds the next
robot, one child per state it may reach: a cell, or in the rotation model forward, a turn or a
wait; nearest its goal first, ties at random, where the paper takes a random order). Each time a node is visited, one
constraint is taken off its tree (breadth first) and PIBT (`qlmujoco.mapf.pibt`, compiled) is
run with those robots fixed; a new configuration becomes a child node on top of the stack, a
known one is passed over (LaCAM*, Okumura, "Improving LaCAM for Scalable Eventually Optimal
Multi-Agent Pathfinding", IJCAI 2023, puts it back on the stack to rewire costs: without the
rewiring that only slowed the search: 17 of 20 instances of 64 robots on a 30 x 30 warehouse
solved in 10 s each, against 19 of 20 in 5 s without it). A node whose tree is used up is dropped. The search ends at a configuration with every robot on its
goal (the path back through the parents is the plan) or when no node is left: then no plan
exists (LaCAM is complete: the constraint trees enumerate every successor of every
configuration reached). It does not rewire costs, so it is not optimal (LaCAM* is).

Priorities per node, as in the paper: at the start the distance to the goal over the largest
distance (farther first); a child adds one for every robot not on its goal and drops to the
fractional part for a robot on it. Lifelong, the start's are `qlmujoco.mapf.pibt.PIBTPlanner`'s
(steps since the goal was set plus a tie-break fixed per robot by the seed): a fractional part
drawn afresh from the distances every step reorders robots that wait side by side, and in the
rotation model that costs most of the throughput (measured: 7 against 58 goals in 80 steps for 8
robots on 24 cells).

Lifelong (`LaCAMPlanner`): each step searches from the current configuration to the current
goals within the step's time limit and executes the plan's first step; when the time runs out
first it falls back to the first successor it generated, the unconstrained PIBT step (as LaCAM
naturally does: that is its first node's first configuration). Robots that share a goal (possible
in a lifelong task stream) need not all stand on it: only the first of them counts for the goal
test. The rotation model uses `qlmujoco.mapf.pibt`'s adaptation for the robots a constraint does
not fix; as the constraints enumerate every action of every robot, the search stays complete
over (cell, heading) configurations.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from .graph import UNREACHABLE, DistanceCache, Graph, PlanningTimeout, distances_to
from .pibt import LifelongPriorities, _pibt_step, check_follow, check_robots, warm_up


class _Constraint:
    """Robot ``agent`` goes to ``node`` (at ``head``ing, rotation model; else -1); with its
    parents, the first ``depth`` robots of the order."""

    __slots__ = ("parent", "agent", "node", "head", "depth")

    def __init__(self, parent, agent: int, node: int, head: int, depth: int) -> None:
        self.parent, self.agent, self.node, self.head, self.depth = parent, agent, node, head, depth


class _Node:
    __slots__ = ("pos", "head", "parent", "priority", "order", "tree")

    def __init__(self, pos, head, parent, priority) -> None:
        self.pos, self.head, self.parent, self.priority = pos, head, parent, priority
        self.order = np.argsort(-priority, kind="stable")
        self.tree = deque([_Constraint(None, -1, -1, -1, 0)])


@dataclass(frozen=True)
class SearchResult:
    """``plan``: int32 (T + 1, n) positions (and ``headings`` int8 (T + 1, n) in the rotation
    model, else None) from the start to the goals, None without one; ``status``: "solved",
    "no_solution" (the search space is exhausted) or "timeout"; ``nodes``: configurations
    generated; ``first_step``: the first configuration generated from the start (PIBT's step),
    None only if the time ran out before it."""

    plan: np.ndarray | None
    headings: np.ndarray | None
    status: str
    nodes: int
    first_step: tuple[np.ndarray, np.ndarray | None] | None


def _key(pos: np.ndarray, head: np.ndarray | None) -> bytes:
    return pos.tobytes() if head is None else pos.tobytes() + head.tobytes()


def search(graph: Graph, table: np.ndarray, slots: np.ndarray, starts: np.ndarray, headings: np.ndarray | None,
           goals: np.ndarray, needs: np.ndarray, priority: np.ndarray, follow: int, rng: np.random.Generator,
           deadline: float, occupied: np.ndarray, reserved: np.ndarray, parked: np.ndarray | None = None) -> SearchResult:
    """LaCAM from ``starts`` (int64 (n,)) to ``goals``; the arguments are those the planner has
    checked: ``table`` int32 (K, n_nodes, 1 or 4) distance rows and ``slots`` each robot's row,
    ``needs`` bool (n,) the robots the goal test asks for, ``priority`` the start's,
    ``deadline`` a `time.perf_counter` value, ``occupied``/``reserved`` int32 (n_nodes,) all -1;
    ``parked`` bool (n,) or None: robots held in place in the first step (the root's successors
    only; later steps may move them, as they will be free by then)."""
    n = starts.size
    rotation = headings is not None
    nb = graph.neighbors
    head0 = headings if rotation else np.zeros(n, dtype=np.int64)
    root = _Node(starts, head0, None, priority)
    explored = {_key(starts, headings): root}
    stack = [root]
    first = None
    generated = 0
    while stack:
        if first is not None and time.perf_counter() > deadline:  # PIBT's step is always made
            return SearchResult(None, None, "timeout", generated, first)
        node = stack[-1]
        if np.array_equal(node.pos[needs], goals[needs]):
            return _plan_back(node, rotation, generated, first)
        if not node.tree:
            stack.pop()
            continue
        c = node.tree.popleft()
        if c.depth < n:
            i = int(node.order[c.depth])
            if parked is not None and node is root and parked[i]:
                succ = [(int(node.pos[i]), int(node.head[i]) if rotation else -1)]
            else:
                succ = _successors(table, slots[i], nb, int(node.pos[i]), int(node.head[i]), rotation, rng)
            for v, h in succ:
                node.tree.append(_Constraint(c, i, v, h, c.depth + 1))
        fixed = np.full(n, -1, dtype=np.int64)
        fixed_head = np.full(n, -1, dtype=np.int64)
        if parked is not None and node is root:
            fixed[parked] = node.pos[parked]
            fixed_head[parked] = node.head[parked] if rotation else -1
        k = c
        while k.depth > 0:
            fixed[k.agent] = k.node
            fixed_head[k.agent] = k.head
            k = k.parent
        next_pos = np.empty(n, dtype=np.int32)
        next_head = np.empty(n, dtype=np.int64)
        ok = _pibt_step(table, slots, nb, node.pos, node.head, rotation, node.order, rng.random((n, 5)), follow,
                        occupied, reserved, fixed, fixed_head, next_pos, next_head)
        if not ok:
            continue
        pos = next_pos.astype(np.int64)
        head = next_head if rotation else None
        if first is None and node is root:
            first = (next_pos.copy(), next_head.astype(np.int8) if rotation else None)
        generated += 1
        key = _key(pos, head)
        if key in explored:  # known: the paper's Algorithm 1 moves on (LaCAM* would rewire)
            continue
        at_goal = pos == goals
        child_priority = np.where(at_goal, node.priority - np.floor(node.priority), node.priority + 1.0)
        child = _Node(pos, head if rotation else head0, node, child_priority)
        explored[key] = child
        stack.append(child)
    return SearchResult(None, None, "no_solution", generated, first)


def _successors(table, slot, nb, v: int, h: int, rotation: bool, rng) -> list[tuple[int, int]]:
    """One robot's next states, (cell, heading; -1 for grid4), nearest the goal first, ties at
    random: the order in which the constraint tree tries them."""
    if rotation:
        states = [(v, h), (v, (h + 1) % 4), (v, (h + 3) % 4)]
        if nb[v, h] >= 0:
            states.append((int(nb[v, h]), h))
        dist = [table[slot, u, g] for u, g in states]
    else:
        states = [(v, -1)] + [(int(u), -1) for u in nb[v] if u >= 0]
        dist = [table[slot, u, 0] for u, _ in states]
    keys = np.asarray(dist, dtype=np.float64) + rng.random(len(states))
    return [states[j] for j in np.argsort(keys)]


def _plan_back(node: _Node, rotation: bool, generated: int, first) -> SearchResult:
    configs = []
    while node is not None:
        configs.append(node)
        node = node.parent
    configs.reverse()
    plan = np.array([c.pos for c in configs], dtype=np.int32)
    heads = np.array([c.head for c in configs], dtype=np.int8) if rotation else None
    return SearchResult(plan, heads, "solved", generated, first)


def initial_priority(table: np.ndarray, slots: np.ndarray, starts: np.ndarray, headings: np.ndarray | None) -> np.ndarray:
    """The paper's start priorities: distance to the goal over the largest one (< 1, farther first)."""
    if headings is None:
        d = table[slots, starts, 0]
    else:
        d = table[slots, starts, headings]
    d = np.where(d >= UNREACHABLE, 0, d).astype(np.float64)
    return d / (d.max() + 1.0)


def _needs(goals: np.ndarray) -> np.ndarray:
    """bool (n,): the first robot of every goal (the goal test asks for these only)."""
    needs = np.zeros(goals.size, dtype=bool)
    needs[np.unique(goals, return_index=True)[1]] = True
    return needs


class LaCAMPlanner(LifelongPriorities):
    """Lifelong LaCAM (module docstring), the `qlmujoco.mapf` calling convention.

    Args:
        follow: follow rule (`qlmujoco.mapf.pibt.FOLLOW_RULES`).
        time_fraction: share of each step's time limit the search may use (the rest covers
            the fallback and the return).
        cache_bytes: memory bound of the distance tables (`DistanceCache`).

    After each step, `last_status` says how it went ("solved": the plan's first step;
    "at_goals": every robot already on its goal, all wait; "fallback": time ran out, PIBT's
    step) and `last_nodes` how many configurations the search generated.
    """

    name = "lacam"
    takes_parked = True
    """`step` takes ``parked`` (`qlmujoco.mapf.pibt.PIBTPlanner.takes_parked`): held in place in
    the step planned, free in the later steps of the search."""

    def __init__(self, follow: str = "any", time_fraction: float = 0.8, cache_bytes: int = 256 * 2**20) -> None:
        self._follow = check_follow(follow)
        self.follow = follow
        if not 0 < time_fraction <= 1:
            raise ValueError(f"time_fraction must be in (0, 1], got {time_fraction!r}")
        self.time_fraction = time_fraction
        self.cache_bytes = cache_bytes
        self.graph: Graph | None = None

    def reset(self, graph: Graph, action_model: str, n_robots: int, seed: int) -> None:
        super().reset(graph, action_model, n_robots, seed)
        self.last_status = ""
        self.last_nodes = 0

    def step(self, positions, headings, goals, time_limit_s: float = 1.0, parked=None):
        """Next positions (int32 (n,)) and headings (int8 (n,), None for grid4), within
        ``time_limit_s`` (PlanningTimeout if not even PIBT's step fits); ``parked`` (bool (n,),
        optional): robots that stay this step (`takes_parked`)."""
        started = time.perf_counter()
        if self.graph is None:
            raise RuntimeError("call reset(graph, action_model, n_robots, seed) first")
        pos, gl, hd = check_robots(self.graph, positions, goals, headings, self.rotation, self.n_robots)
        priority = self.priorities(pos, gl)  # PIBTPlanner's: a fixed tie-break keeps the order
        slots = self.cache.slots(gl)
        table = self.cache.table
        table = table.reshape(table.shape[0], table.shape[1], -1)
        head = hd if self.rotation else None
        deadline = started + self.time_fraction * time_limit_s
        hold = None if parked is None else np.asarray(parked, dtype=bool)
        result = search(self.graph, table, slots, pos, head, gl, _needs(gl), priority, self._follow, self.rng,
                        deadline, self._occupied, self._reserved, hold)
        self.last_nodes = result.nodes
        if result.status == "solved" and len(result.plan) > 1:
            self.last_status = "solved"
            return result.plan[1].copy(), (result.headings[1].copy() if self.rotation else None)
        if result.status == "solved":
            self.last_status = "at_goals"
            return pos.astype(np.int32), (hd.astype(np.int8) if self.rotation else None)
        if result.first_step is None:
            self.last_status = "timeout"
            raise PlanningTimeout(f"LaCAM: no configuration within {time_limit_s} s")
        self.last_status = "fallback"
        return result.first_step


def solve(graph: Graph, starts, goals, follow: str = "any", seed: int = 0,
          time_limit_s: float = 10.0) -> np.ndarray | None:
    """One-shot MAPF by LaCAM (grid4). Returns int32 (T + 1, n), row t the robots' nodes at time
    t, row T every robot on its goal; None when none exists or the time runs out (`solve_result`
    tells which)."""
    return solve_result(graph, starts, goals, follow, seed, time_limit_s).plan


def solve_result(graph: Graph, starts, goals, follow: str = "any", seed: int = 0,
                 time_limit_s: float = 10.0) -> SearchResult:
    """`solve` with the search's status and size (`SearchResult`); the clock starts after the
    kernels are loaded."""
    warm_up(False)
    distances_to(graph, int(np.asarray(goals).ravel()[0])) if np.asarray(goals).size else None
    started = time.perf_counter()
    pos, gl, _ = check_robots(graph, starts, goals, None, False)
    if np.unique(gl).size != gl.size:
        raise ValueError("one-shot MAPF needs distinct goals")
    cache = DistanceCache(graph, "grid4", max_bytes=0)
    slots = cache.slots(gl)
    table = cache.table.reshape(cache.table.shape[0], graph.n_nodes, 1)
    if (table[slots, pos, 0] >= UNREACHABLE).any():
        return SearchResult(None, None, "no_solution", 0, None)
    occupied = np.full(graph.n_nodes, -1, dtype=np.int32)
    reserved = np.full(graph.n_nodes, -1, dtype=np.int32)
    return search(graph, table, slots, pos, None, gl, np.ones(gl.size, dtype=bool),
                  initial_priority(table, slots, pos, None), check_follow(follow), np.random.default_rng(seed),
                  started + time_limit_s, occupied, reserved)
