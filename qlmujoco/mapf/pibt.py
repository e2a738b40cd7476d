"""PIBT: one step for every robot at once, by priority inheritance with backtracking.

Okumura, Machida, Defago and Tamura, "Priority Inheritance with Backtracking for Iterative
Multi-agent Path Finding", Artificial Intelligence 310 (2022) 103752 (IJCAI 2019 before it),
Algorithm 1. Each step the robots, highest priority first, pick the next cell among their
neighbours and their own cell, nearest to their goal first (exact BFS distances,
`qlmujoco.mapf.graph`), ties broken at random. A robot that picks a cell held by a robot not yet
decided lends it its priority: that robot must pick next (never the cell of the robot that
pushed it, which would be a swap); if it can go nowhere, it stays and the pusher backtracks to its
next candidate. Priority: the steps since the robot last reached or was given a goal, plus a
tie-break in [0, 1) fixed per robot by the seed (the paper's eta_i + epsilon_i), so a robot kept
from its goal rises until it wins.

Follow rules (`FOLLOW_RULES`): "any" (the League's and the paper's: a robot may enter a cell
vacated in the same step, rotations of three or more robots included); "lower" (chapter 3's:
only a cell vacated by a robot of lower index, `qlmujoco.fleet.centralized`'s "index" rule;
rotations are then impossible); "none" (no cell held at the start of the step may be entered;
PIBT then pushes no one and is a priority-ordered greedy step).

Rotation model (the League's: forward, turn clockwise, turn counter-clockwise, wait). PIBT plans
over cells as above; the cell a robot picked becomes an action as in the League's own default
planner (MAPF-Competition/Start-Kit, ``default_planner/pibt.cpp``, ``getAction`` and
``moveCheck``, 2024 edition): the cell straight ahead is a forward move; any other neighbour a
turn towards it (a cell behind: the turn whose heading is nearer the goal, clockwise on a tie),
and the robot stays; its own cell the in-place action (wait or a turn) that leaves it nearest
the goal. A robot that planned to enter the cell of a robot that stays waits instead, and so on
back along the chain, so no move is ever made into a cell not vacated. Candidates are ordered by
the rotation-model distance of what each commits to (turns needed, then the distance from the
new cell at the new heading), ties broken towards the cell ahead (as the start kit does), then at
random. Rotating robots stay in their cell, as the movement rule requires.

`PIBTPlanner` is the lifelong planner (the `qlmujoco.mapf` calling convention); `solve` runs it
to all goals for one-shot MAPF, the whole loop compiled. The hot loop (`_pibt_step`) is
compiled; step times for 100 to 1,000 robots: `qlmujoco.studies.benchmark_mapf` and
docs/mapf_planners.md.
"""

from __future__ import annotations


import numba
import numpy as np

from .graph import ACTION_MODELS, DistanceCache, Graph, grid_graph

FOLLOW_RULES = ("any", "lower", "none")
TIEBREAKS = ("seeded", "index")
"""Per-robot priority tie-breaks: "seeded", a random order drawn from the seed; "index", robot
i gets i / (n + 1) (a higher index wins a tie, as pymapf's PIBT does)."""
STAY = 4
"""Candidate slot of staying in place (slots 0..3 are the graph's move slots)."""


@numba.njit(cache=True)
def _candidate_key(table, slot, neighbors, v, h, c, rotation, noise):
    """Sort key of candidate slot ``c`` (0..3 a move, `STAY`) for a robot at ``v`` heading ``h``:
    4 * distance + 2 * (not straight ahead, rotation model only) + noise in [0, 1); -1 if the
    move does not exist."""
    if c == STAY:
        u = v
    else:
        u = neighbors[v, c]
        if u < 0:
            return -1.0
    if not rotation:
        return 4.0 * table[slot, u, 0] + noise
    if c == STAY:
        return 4.0 * table[slot, v, h] + 2.0 + noise
    turns = (c - h) % 4
    if turns == 3:
        turns = 1
    ahead = 0.0 if turns == 0 else 2.0
    return 4.0 * (turns + table[slot, u, c]) + ahead + noise


@numba.njit(cache=True)
def _push_frame(depth, robot, parent, agent, parent_of, cand, n_cand, tried, table, slots, neighbors, pos,
                head, rotation, noise):
    """Put ``robot`` (pushed by ``parent``, -1 for none) on the stack with its candidates sorted."""
    agent[depth] = robot
    parent_of[depth] = parent
    keys = np.empty(5, dtype=np.float64)
    k = 0
    v = pos[robot]
    h = head[robot] if rotation else 0
    for c in range(5):
        key = _candidate_key(table, slots[robot], neighbors, v, h, c, rotation, noise[robot, c])
        if key < 0:
            continue
        j = k  # insertion sort, at most 5 entries
        while j > 0 and keys[j - 1] > key:
            keys[j] = keys[j - 1]
            cand[depth, j] = cand[depth, j - 1]
            j -= 1
        keys[j] = key
        cand[depth, j] = v if c == STAY else neighbors[v, c]
        k += 1
    n_cand[depth] = k
    tried[depth] = 0
    return depth + 1


@numba.njit(cache=True)
def _pibt_root(root, table, slots, neighbors, pos, head, rotation, noise, follow, occupied, reserved, nxt,
               agent, parent_of, cand, n_cand, tried, failed):
    """Algorithm 1 of the paper from ``root``, with an explicit stack instead of recursion."""
    depth = _push_frame(0, root, -1, agent, parent_of, cand, n_cand, tried, table, slots, neighbors, pos, head,
                        rotation, noise)
    child_valid = False
    while depth > 0:
        t = depth - 1
        a = agent[t]
        if child_valid:  # the robot a pushed found a cell: a keeps its own
            depth -= 1
            continue
        pushed = False
        decided = False
        while tried[t] < n_cand[t]:
            v = cand[t, tried[t]]
            tried[t] += 1
            if reserved[v] >= 0:
                continue
            k = occupied[v]
            if k >= 0 and k != a and nxt[k] == pos[a]:
                continue  # a swap: k (the robot that pushed a, or one LaCAM fixed) moves into a's cell
            if k >= 0 and k != a and (follow == 2 or (follow == 1 and k > a)):
                continue  # following k is not allowed
            reserved[v] = a
            nxt[a] = v
            if k >= 0 and k != a and nxt[k] < 0:
                depth = _push_frame(depth, k, a, agent, parent_of, cand, n_cand, tried, table, slots, neighbors,
                                    pos, head, rotation, noise)
                pushed = True
            else:
                decided = True
            break
        if pushed:
            child_valid = False
            continue
        if decided:
            child_valid = True
            depth -= 1
            continue
        nxt[a] = pos[a]  # nowhere to go: stay, and tell the pusher to backtrack
        holder = reserved[pos[a]]
        if holder >= 0 and holder != parent_of[t]:
            failed[0] = True  # a fixed robot (LaCAM's constraint) meant to enter a's cell
        reserved[pos[a]] = a
        child_valid = False
        depth -= 1


@numba.njit(cache=True)
def _rotation_actions(table, slots, neighbors, pos, head, nxt, reserved, fixed_head, next_pos, next_head):
    """Turn PIBT's cells into rotation-model actions (module docstring): forward only into the
    cell ahead and only if its holder leaves; otherwise turn or wait in place. A robot with
    ``fixed_head[i] >= 0`` (LaCAM's constraint on its whole next state) takes that heading, and
    its forward move (``nxt[i]`` ahead) must stand: returns False if a chain of waits stops it."""
    n = pos.shape[0]
    moving = np.zeros(n, dtype=np.bool_)
    stack = np.empty(n, dtype=np.int64)
    top = 0
    for i in range(n):
        v, h, u, s = pos[i], head[i], nxt[i], slots[i]
        next_head[i] = h
        if fixed_head[i] >= 0:
            next_head[i] = fixed_head[i]
            moving[i] = u != v
        elif u == v:
            best = table[s, v, h]
            for turned in ((h + 1) % 4, (h + 3) % 4):
                if table[s, v, turned] < best:
                    best = table[s, v, turned]
                    next_head[i] = turned
        else:
            d = 0
            while neighbors[v, d] != u:
                d += 1
            diff = (d - h) % 4
            if diff == 0:
                moving[i] = True
            elif diff == 1:
                next_head[i] = (h + 1) % 4
            elif diff == 3:
                next_head[i] = (h + 3) % 4
            elif table[s, v, (h + 3) % 4] < table[s, v, (h + 1) % 4]:
                next_head[i] = (h + 3) % 4
            else:
                next_head[i] = (h + 1) % 4
        if not moving[i]:
            stack[top] = i
            top += 1
    while top > 0:  # whoever meant to enter the cell of a robot that stays waits too
        top -= 1
        k = stack[top]
        j = reserved[pos[k]]
        if j >= 0 and j != k and moving[j]:
            if fixed_head[j] >= 0:
                return False
            moving[j] = False
            stack[top] = j
            top += 1
    for i in range(n):
        next_pos[i] = nxt[i] if moving[i] else pos[i]
    return True


@numba.njit(cache=True)
def _pibt_step(table, slots, neighbors, pos, head, rotation, order, noise, follow, occupied, reserved,
               fixed, fixed_head, next_pos, next_head):
    """One PIBT step for all robots (``order``: highest priority first); returns False when
    the fixed cells (``fixed[i] >= 0``: robot i must pick that cell, LaCAM's constraints; -1
    elsewhere; with the rotation model ``fixed_head[i]`` its next heading, a turn or wait when
    the cell is its own) admit no valid step. ``occupied`` and ``reserved`` (int32 (n_nodes,))
    are all -1 on entry and on return."""
    n = pos.shape[0]
    for i in range(n):
        occupied[pos[i]] = i
    nxt = np.full(n, -1, dtype=np.int64)
    failed = np.zeros(1, dtype=np.bool_)
    for i in range(n):  # the fixed robots first, checked as PIBT checks its own choices
        v = fixed[i]
        if v < 0:
            continue
        k = occupied[v]
        if reserved[v] >= 0 or (k >= 0 and k != i and (follow == 2 or (follow == 1 and k > i)
                                                      or (fixed[k] == pos[i]))):
            failed[0] = True
            break
        reserved[v] = i
        nxt[i] = v
    agent = np.empty(n, dtype=np.int64)
    parent_of = np.empty(n, dtype=np.int64)
    cand = np.empty((n, 5), dtype=np.int64)
    n_cand = np.empty(n, dtype=np.int64)
    tried = np.empty(n, dtype=np.int64)
    if not failed[0]:
        for r in order:
            if nxt[r] < 0:
                _pibt_root(r, table, slots, neighbors, pos, head, rotation, noise, follow, occupied, reserved, nxt,
                           agent, parent_of, cand, n_cand, tried, failed)
                if failed[0]:
                    break
    if not failed[0]:
        if rotation:
            if not _rotation_actions(table, slots, neighbors, pos, head, nxt, reserved, fixed_head, next_pos,
                                     next_head):
                failed[0] = True
        else:
            for i in range(n):
                next_pos[i] = nxt[i]
    for i in range(n):
        occupied[pos[i]] = -1
        if nxt[i] >= 0:
            reserved[nxt[i]] = -1
    return not failed[0]


_WARM: set = set()


def warm_up(rotation: bool) -> None:
    """Compile (or load from the kernel cache) `_pibt_step` and the distance kernels for one
    action model, once per process, on a 1 x 2 grid: so that no planning clock ever runs over a
    compilation."""
    if rotation in _WARM:
        return
    DistanceCache(grid_graph(np.ones((1, 2), dtype=bool)), "rotation" if rotation else "grid4").slots([0])
    nb = np.array([[1, -1, -1, -1], [-1, -1, 0, -1]], dtype=np.int32)
    nb.setflags(write=False)  # as `Graph.neighbors` is: a type of its own to numba
    table = np.zeros((1, 2, 4 if rotation else 1), dtype=np.int32)
    _pibt_step(table, np.zeros(1, np.int64), nb, np.zeros(1, np.int64), np.zeros(1, np.int64), rotation,
               np.zeros(1, np.int64), np.zeros((1, 5)), 0, np.full(2, -1, np.int32), np.full(2, -1, np.int32),
               np.full(1, -1, np.int64), np.full(1, -1, np.int64), np.empty(1, np.int32), np.empty(1, np.int64))
    _WARM.add(rotation)


def check_follow(follow: str) -> int:
    """The kernel's code of a follow rule (ValueError naming the allowed ones)."""
    if follow not in FOLLOW_RULES:
        raise ValueError(f"follow must be one of {FOLLOW_RULES}, got {follow!r}")
    return FOLLOW_RULES.index(follow)


def check_robots(graph: Graph, positions, goals, headings, rotation: bool, n_robots: int | None = None):
    """positions, goals as int64 and headings as int64 (zeros for grid4), checked: in range, on
    free nodes, positions distinct, headings 0..3 exactly when the model rotates."""
    pos = np.asarray(positions, dtype=np.int64).ravel()
    gl = np.asarray(goals, dtype=np.int64).ravel()
    n = pos.size if n_robots is None else n_robots
    if pos.size != n or gl.size != n:
        raise ValueError(f"positions and goals must hold {n} robots each, got {pos.size} and {gl.size}")
    for name, a in (("position", pos), ("goal", gl)):
        if n and (a.min() < 0 or a.max() >= graph.n_nodes or not graph.free[a].all()):
            bad = next(int(x) for x in a if not 0 <= x < graph.n_nodes or not graph.free[x])
            raise ValueError(f"{name} {bad} is not a free node of the graph (0..{graph.n_nodes - 1})")
    if np.unique(pos).size != n:
        raise ValueError("two robots share a position")
    if rotation:
        if headings is None:
            raise ValueError("the rotation model needs headings (int 0..3 per robot)")
        hd = np.asarray(headings, dtype=np.int64).ravel()
        if hd.size != n or (n and (hd.min() < 0 or hd.max() > 3)):
            raise ValueError(f"headings must be {n} integers in 0..3")
    else:
        if headings is not None:
            raise ValueError("the grid4 model takes no headings (pass None)")
        hd = np.zeros(n, dtype=np.int64)
    return pos, gl, hd


class LifelongPriorities:
    """What PIBT and LaCAM keep across the steps of a lifelong run: the distance tables, the
    seeded generator, and the paper's priorities (steps since the robot's goal last changed or
    was reached, plus a fixed per-robot tie-break in [0, 1)). `PIBTPlanner` and
    `qlmujoco.mapf.lacam.LaCAMPlanner` share it; ``tiebreak`` "seeded" draws the tie-break from
    ``seed``, "index" takes robot i's as i / (n + 1)."""

    tiebreak = "seeded"
    cache_bytes = 256 * 2**20

    def reset(self, graph: Graph, action_model: str, n_robots: int, seed: int) -> None:
        if action_model not in ACTION_MODELS:
            raise ValueError(f"action_model must be one of {ACTION_MODELS}, got {action_model!r}")
        self.graph = graph
        self.rotation = action_model == "rotation"
        self.cache = DistanceCache(graph, action_model, self.cache_bytes)
        self.n_robots = int(n_robots)
        self.rng = np.random.default_rng(seed)
        if self.tiebreak == "seeded":
            self.epsilon = self.rng.permutation(self.n_robots) / (self.n_robots + 1.0)
        else:
            self.epsilon = np.arange(self.n_robots) / (self.n_robots + 1.0)
        self.elapsed = np.zeros(self.n_robots, dtype=np.int64)
        self._last_goals = np.full(self.n_robots, -1, dtype=np.int64)
        self._occupied = np.full(graph.n_nodes, -1, dtype=np.int32)
        self._reserved = np.full(graph.n_nodes, -1, dtype=np.int32)
        warm_up(self.rotation)

    def priorities(self, positions: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """Update and return eta + epsilon: eta counts the steps since the robot last stood on
        its goal or was given a new one."""
        fresh = (goals != self._last_goals) | (positions == goals)
        self.elapsed = np.where(fresh, 0, self.elapsed + 1)
        self._last_goals = goals.copy()
        return self.elapsed + self.epsilon


class PIBTPlanner(LifelongPriorities):
    """Lifelong PIBT (module docstring): ``reset(graph, action_model, n_robots, seed)``, then
    ``step(positions, headings, goals, time_limit_s)`` each step.

    Args:
        follow: follow rule, one of `FOLLOW_RULES`.
        tiebreak: per-robot priority tie-break, one of `TIEBREAKS`.
        candidate_rank: None to break ties between equally near cells at random (seeded, drawn
            anew each step, the paper's choice); or 5 ranks, one per slot (east, south, west,
            north, stay), lower first: a fixed order (the peer check uses pymapf's).
        cache_bytes: memory bound of the distance tables (`DistanceCache`).
    """

    name = "pibt"
    takes_parked = True
    """`step` takes ``parked``: robots that must stay this step (a lift's queue or car,
    `qlmujoco.warehouse.lifts`), fixed in place before anyone plans, so no one pushes them."""

    def __init__(self, follow: str = "any", tiebreak: str = "seeded", candidate_rank=None,
                 cache_bytes: int = 256 * 2**20) -> None:
        self._follow = check_follow(follow)
        self.follow = follow
        if tiebreak not in TIEBREAKS:
            raise ValueError(f"tiebreak must be one of {TIEBREAKS}, got {tiebreak!r}")
        self.tiebreak = tiebreak
        if candidate_rank is not None:
            rank = np.asarray(candidate_rank, dtype=np.float64)
            if rank.shape != (5,) or sorted(rank.tolist()) != [0, 1, 2, 3, 4]:
                raise ValueError("candidate_rank must rank the 5 slots 0..4, each once")
            candidate_rank = rank / 5.0
        self.candidate_rank = candidate_rank
        self.cache_bytes = cache_bytes
        self.graph: Graph | None = None

    def step(self, positions, headings, goals, time_limit_s: float = 1.0, parked=None):
        """Next positions (int32 (n,)) and headings (int8 (n,), None for grid4). PIBT is one
        pass, so it does not watch ``time_limit_s`` (a step takes milliseconds). ``parked``
        (bool (n,), optional): robots that stay this step (`takes_parked`)."""
        if self.graph is None:
            raise RuntimeError("call reset(graph, action_model, n_robots, seed) first")
        pos, gl, hd = check_robots(self.graph, positions, goals, headings, self.rotation, self.n_robots)
        priority = self.priorities(pos, gl)
        order = np.argsort(-priority, kind="stable")
        slots = self.cache.slots(gl)
        table = self.cache.table
        table = table.reshape(table.shape[0], table.shape[1], -1)
        if self.candidate_rank is None:
            noise = self.rng.random((self.n_robots, 5))
        else:
            noise = np.broadcast_to(self.candidate_rank, (self.n_robots, 5)).copy()
        next_pos = np.empty(self.n_robots, dtype=np.int32)
        next_head = np.empty(self.n_robots, dtype=np.int64)
        none = np.full(self.n_robots, -1, dtype=np.int64)
        fixed = none if parked is None else np.where(np.asarray(parked, dtype=bool), pos, -1)
        fixed_head = none if parked is None or not self.rotation else np.where(fixed >= 0, hd, -1)
        _pibt_step(table, slots, self.graph.neighbors, pos, hd, self.rotation, order, noise, self._follow,
                   self._occupied, self._reserved, fixed, fixed_head, next_pos, next_head)
        return next_pos, (next_head.astype(np.int8) if self.rotation else None)


def default_max_steps(graph: Graph, n_robots: int) -> int:
    """The one-shot step cap: free cells + 4 per robot + 8 (pymapf's PIBT's default)."""
    return int(graph.free.sum()) + 4 * n_robots + 8


@numba.njit(cache=True)
def _solve_loop(table, slots, neighbors, starts, goals, epsilon, rank, random_ties, seed, follow, occupied, reserved,
                out):
    """One-shot PIBT, every step compiled: fills ``out`` (int32 (max_steps + 1, n)) row by row
    and returns T, the first time every robot stands on its goal, or -1 if it never does."""
    n = starts.shape[0]
    if random_ties:
        np.random.seed(seed)
    pos = starts.copy()
    out[0, :] = pos
    elapsed = np.zeros(n, dtype=np.int64)
    head = np.zeros(n, dtype=np.int64)
    none = np.full(n, -1, dtype=np.int64)
    noise = np.empty((n, 5), dtype=np.float64)
    next_pos = np.empty(n, dtype=np.int32)
    next_head = np.empty(n, dtype=np.int64)
    for t in range(out.shape[0]):
        done = True
        for i in range(n):
            if pos[i] != goals[i]:
                done = False
            elapsed[i] = 0 if (t == 0 or pos[i] == goals[i]) else elapsed[i] + 1
        if done:
            return t
        if t + 1 == out.shape[0]:
            break
        order = np.argsort(-(elapsed + epsilon))  # epsilon makes every priority distinct
        for i in range(n):
            for c in range(5):
                noise[i, c] = np.random.random() if random_ties else rank[c]
        _pibt_step(table, slots, neighbors, pos, head, False, order, noise, follow, occupied, reserved, none, none,
                   next_pos, next_head)
        for i in range(n):
            pos[i] = next_pos[i]
        out[t + 1, :] = pos
    return -1


def solve(graph: Graph, starts, goals, follow: str = "any", seed: int = 0, max_steps: int | None = None,
          tiebreak: str = "seeded", candidate_rank=None) -> np.ndarray | None:
    """One-shot MAPF by PIBT (grid4): steps until every robot stands on its goal, the whole loop
    compiled (`PIBTPlanner`'s rules; random ties from numba's generator seeded by ``seed``).

    Returns:
        int32 (T + 1, n): row t the robots' nodes at time t, row 0 the starts, row T the goals
        (T the first time all stand on them); None when ``max_steps`` (default
        `default_max_steps`) runs out first (PIBT is incomplete).
    """
    pos, gl, _ = check_robots(graph, starts, goals, None, False)
    planner = PIBTPlanner(follow=follow, tiebreak=tiebreak, candidate_rank=candidate_rank)
    planner.reset(graph, "grid4", pos.size, seed)
    slots = planner.cache.slots(gl)
    table = planner.cache.table.reshape(planner.cache.table.shape[0], graph.n_nodes, 1)
    limit = default_max_steps(graph, pos.size) if max_steps is None else int(max_steps)
    out = np.empty((limit + 1, pos.size), dtype=np.int32)
    rank = np.zeros(5) if planner.candidate_rank is None else planner.candidate_rank
    t = _solve_loop(table, slots, graph.neighbors, pos, gl, planner.epsilon, rank, planner.candidate_rank is None,
                    int(seed), planner._follow, planner._occupied, planner._reserved, out)
    return None if t < 0 else out[:t + 1].copy()
