"""The action dependency graph of a grid plan: robots that are late make those that follow them wait.

Hoenig, Kiesel, Tinka, Durham and Ayanian (2019), "Persistent and Robust Execution of MAPF
Schedules in Warehouses", IEEE Robotics and Automation Letters 4(2), 1125-1131, section IV. A
MAPF plan says where every robot stands at every time step; robots that execute it by the clock
collide as soon as one of them is slower than the plan (a turn, an acceleration, a slowed motor).
The action dependency graph (ADG) keeps only the order the plan fixes and drops its times:

* **Actions**: per robot, the sequence of its moves (from node, to node, plan step k: the move
  from time k to time k + 1), waits dropped (a wait is no action: the robot simply does not start
  its next move yet).
* **Type-1 edges**: each robot's moves in its own order (move m + 1 after move m).
* **Type-2 edges**: from robot i's move that *leaves* a node at step k to every move of another
  robot j that *enters* that node at a step k' >= k (the paper's ``s_k^i = g_k'^j, t_k^i <=
  t_k'^j``). Robot j may enter the node only once robot i has left it and arrived.

Execution: a robot starts its next move as soon as every move it depends on is done (`ADGState`),
not at the plan's time. Hoenig et al. prove that a conflict-free plan executed this way never puts
two robots in one node or on one edge, whatever the robots' speeds, and that the graph is acyclic
when the plan has no cycle of robots following one another in one step.

One case the paper leaves out: the League's rule (``follow="any"``) allows a cycle of robots that
each enter the node the next one leaves in the same step (a rotation round a 2 x 2 block). Its
type-2 edges form a cycle, so no robot of it could ever start. We drop those same-step edges
inside the cycle and make the cycle's moves a **group** that starts together (every member waits
until all members could start), as `qlmujoco.fleet.sim` does; no other edge enters or leaves such a
cycle in that step (each node has one enterer, each leaver one follower), so the graph stays
acyclic.

Dependencies are kept in reduced form: robot j's moves are done in order, so "moves a, b, c of
robot i are done" is "robot i has done move max(a, b, c)"; ``needs[j][b]`` lists one (i, m) per
other robot. ``edges`` keeps every type-2 edge of the definition (for tests and counts).

`execute` runs the graph with given move durations (point robots, events in continuous time): the
test of the guarantee without physics, and `clock_schedule` runs the same moves by the plan's
clock (each move at its step's time or when the robot is free), the executor without the graph.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class ADG:
    """An action dependency graph (module docstring).

    Attributes:
        moves: per robot, int (m_i, 3): from node, to node, plan step k (the move of step k).
        needs: per robot, per move, ((i, m), ...): robot i's move m (and so all its moves before
            it) must be done before this move starts; one entry per other robot, type-2 only.
        groups: per robot, per move, the group index of a same-step following cycle, or -1.
        group_members: per group, ((robot, move), ...), the moves that start together.
        edges: every type-2 edge ((i, a), (j, b)): robot i's move a before robot j's move b.
        plan_steps: the plan's steps T (positions had T + 1 rows).
    """

    moves: tuple
    needs: tuple
    groups: tuple
    group_members: tuple
    edges: tuple
    plan_steps: int

    @property
    def n_robots(self) -> int:
        return len(self.moves)

    @property
    def n_moves(self) -> int:
        return int(sum(m.shape[0] for m in self.moves))


def robot_moves(positions: np.ndarray) -> tuple:
    """Per robot, int (m_i, 3): (from, to, step k) of each step where its node changes."""
    positions = np.asarray(positions)
    out = []
    for i in range(positions.shape[1]):
        k = np.flatnonzero(positions[1:, i] != positions[:-1, i])
        out.append(np.stack([positions[k, i], positions[k + 1, i], k], axis=1).astype(np.int64).reshape(-1, 3))
    return tuple(out)


def _following_cycles(moves: tuple) -> list[list[tuple[int, int]]]:
    """Cycles of robots that, in one step, each enter the node the next one leaves."""
    by_step: dict[int, dict[int, tuple[int, int]]] = {}  # step -> {from node: (robot, move)}
    for i, m in enumerate(moves):
        for a, (frm, _, k) in enumerate(m.tolist()):
            by_step.setdefault(k, {})[frm] = (i, a)
    cycles = []
    for k, leaving in by_step.items():
        seen: set = set()
        for start in leaving.values():
            chain, cur = [], start
            while cur is not None and cur not in seen and cur not in chain:
                chain.append(cur)
                cur = leaving.get(int(moves[cur[0]][cur[1], 1]))  # who leaves the node cur enters
            if cur is not None and cur in chain:
                cycles.append(chain[chain.index(cur):])
            seen.update(chain)
    return cycles


def build_adg(positions) -> ADG:
    """The ADG of a plan: ``positions`` int (T + 1, n), each robot's node at each time step
    (conflict-free under the plan's rules; `qlmujoco.mapf.validator`)."""
    positions = np.asarray(positions)
    if positions.ndim != 2 or positions.shape[0] < 1:
        raise ValueError(f"positions must be (T + 1, n_robots), got shape {positions.shape}")
    moves = robot_moves(positions)
    leaves: dict[int, list[tuple[int, int, int]]] = {}  # node -> [(step, robot, move)]
    enters: dict[int, list[tuple[int, int, int]]] = {}
    for i, m in enumerate(moves):
        for a, (frm, to, k) in enumerate(m.tolist()):
            leaves.setdefault(frm, []).append((k, i, a))
            enters.setdefault(to, []).append((k, i, a))
    cycles = _following_cycles(moves)
    in_cycle = {member: g for g, cycle in enumerate(cycles) for member in cycle}
    edges = []
    for node, outs in leaves.items():
        for k, i, a in outs:
            for k2, j, b in enters.get(node, ()):
                if j != i and k <= k2:
                    if k == k2 and (i, a) in in_cycle and in_cycle.get((j, b)) == in_cycle[(i, a)]:
                        continue  # inside a following cycle: the group starts together instead
                    edges.append(((i, a), (j, b)))
    reduced = [[{} for _ in range(m.shape[0])] for m in moves]
    for (i, a), (j, b) in edges:
        need = reduced[j][b]
        need[i] = max(need.get(i, -1), a)
    groups = [np.full(m.shape[0], -1, dtype=np.int64) for m in moves]
    for g, cycle in enumerate(cycles):
        for i, a in cycle:
            groups[i][a] = g
    return ADG(moves=moves,
               needs=tuple(tuple(tuple(sorted(d.items())) for d in per) for per in reduced),
               groups=tuple(tuple(int(x) for x in g) for g in groups),
               group_members=tuple(tuple(c) for c in cycles),
               edges=tuple(sorted(edges)),
               plan_steps=int(positions.shape[0] - 1))


class ADGState:
    """Which moves are done and which may start (Hoenig et al. 2019's execution rule).

    ``done[i]``: moves robot i has finished; ``started[i]``: moves it has begun (one more than
    ``done[i]`` while a move is under way)."""

    def __init__(self, adg: ADG):
        self.adg = adg
        self.done = np.zeros(adg.n_robots, dtype=np.int64)
        self.started = np.zeros(adg.n_robots, dtype=np.int64)

    def busy(self, i: int) -> bool:
        return bool(self.started[i] > self.done[i])

    def finished(self, i: int | None = None) -> bool:
        """Robot i (or every robot) has done all its moves."""
        total = np.array([m.shape[0] for m in self.adg.moves])
        return bool(np.all(self.done >= total)) if i is None else bool(self.done[i] >= total[i])

    def _ready(self, i: int, a: int) -> bool:
        """Robot i stands before its move a, and every move that one depends on is done."""
        return self.done[i] == a and all(self.done[j] > m for j, m in self.adg.needs[i][a])

    def can_start(self, i: int) -> bool:
        """Robot i is idle, has a move left, and that move (and its whole group) may start."""
        a = int(self.done[i])
        if self.busy(i) or a >= self.adg.moves[i].shape[0]:
            return False
        g = self.adg.groups[i][a]
        if g < 0:
            return self._ready(i, a)
        return all(self._ready(j, b) for j, b in self.adg.group_members[g])

    def start(self, i: int) -> int:
        """Begin robot i's next move; returns its index."""
        if not self.can_start(i):
            raise ValueError(f"robot {i}: move {int(self.done[i])} may not start yet")
        self.started[i] += 1
        return int(self.done[i])

    def finish(self, i: int) -> None:
        if not self.busy(i):
            raise ValueError(f"robot {i}: no move under way")
        self.done[i] += 1


def execute(adg: ADG, duration) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Run the ADG with point robots: move m of robot i takes ``duration(i, m)`` time units and
    starts as soon as `ADGState` allows. Returns per robot the start and end time of each move.

    Raises RuntimeError when robots are left whose moves can never start (a cyclic graph)."""
    state = ADGState(adg)
    starts = [np.full(m.shape[0], np.nan) for m in adg.moves]
    ends = [np.full(m.shape[0], np.nan) for m in adg.moves]
    events: list[tuple[float, int]] = []
    t = 0.0
    while True:
        for i in range(adg.n_robots):
            if state.can_start(i):
                a = state.start(i)
                starts[i][a] = t
                ends[i][a] = t + float(duration(i, a))
                heapq.heappush(events, (ends[i][a], i))
        if not events:
            break
        t, i = heapq.heappop(events)
        state.finish(i)
        while events and events[0][0] == t:  # every move ending now, before anyone starts
            state.finish(heapq.heappop(events)[1])
    if not state.finished():
        stuck = [i for i in range(adg.n_robots) if not state.finished(i)]
        raise RuntimeError(f"robots {stuck} can never start their next move: the graph has a cycle")
    return starts, ends


def clock_schedule(adg: ADG, duration, step_time: float) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The same moves by the plan's clock, no graph: move m of robot i (plan step k) starts at
    ``k * step_time`` or when the robot's previous move ends, whichever is later."""
    starts, ends = [], []
    for i, m in enumerate(adg.moves):
        s, e, free = np.zeros(m.shape[0]), np.zeros(m.shape[0]), 0.0
        for a, k in enumerate(m[:, 2].tolist()):
            s[a] = max(k * step_time, free)
            e[a] = free = s[a] + float(duration(i, a))
        starts.append(s)
        ends.append(e)
    return starts, ends


def positions_at(adg: ADG, start_nodes, starts, ends, xy, t: float) -> np.ndarray:
    """(n, 2): each point robot's place at time t (``xy(node)`` -> its coordinates), linear along
    a move between its start and end time, at its node otherwise."""
    out = np.zeros((adg.n_robots, 2))
    for i, m in enumerate(adg.moves):
        node, p = int(start_nodes[i]), None
        for a in range(m.shape[0]):
            if t < starts[i][a]:
                break
            if t < ends[i][a]:
                f = (t - starts[i][a]) / (ends[i][a] - starts[i][a])
                p = (1 - f) * np.asarray(xy(int(m[a, 0]))) + f * np.asarray(xy(int(m[a, 1])))
                break
            node = int(m[a, 1])
        out[i] = xy(node) if p is None else p
    return out
