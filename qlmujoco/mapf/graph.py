"""The graph every MAPF planner of `qlmujoco.mapf` plans over, its distances and their cache.

A `Graph` is a grid of cells or plain adjacency:

- grid (``height, width > 0``): node ``row * width + col`` (the League of Robot Runners' row-major
  cell index), blocked cells included as nodes with no moves; ``neighbors[v, d]`` is the cell one
  move away in direction ``d``: 0 east (col + 1), 1 south (row + 1), 2 west (col - 1), 3 north
  (row - 1) (the League's orientation order), -1 where the border or a blocked cell stops it.
- adjacency (``height = width = 0``, e.g. the two-floor library): ``neighbors[v]`` lists the
  nodes one move away, padded with -1; the slots carry no direction, so the rotation model is
  refused on it.

Edges go both ways (checked on construction): the distances below are those *to* a goal, found
by one breadth-first search *from* it.

Action models (`ACTION_MODELS`): "grid4", chapter 3's four moves and wait; "rotation", the
League's forward (one cell along the heading), turn clockwise (heading + 1 mod 4), turn
counter-clockwise (heading - 1 mod 4) and wait, headings 0..3 in the direction order above.

Distances: `distances_to` gives the fewest moves from every node to a goal (grid4), by the
compiled BFS of `qlmujoco.fleet.layout` (``_bfs_into``, reused, not copied);
`rotation_distances_to` the fewest rotation-model actions from every (node, heading) until the
robot stands on the goal, facing any way. Unreachable is `UNREACHABLE`, a constant large
enough to dwarf any path and small enough that adding two never overflows int32.
`DistanceCache` keeps one table per goal for lifelong runs (bounded, least recently used out).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numba
import numpy as np

from ..fleet.layout import _bfs_into

UNREACHABLE = 1 << 29
"""Distance of a node from which the goal cannot be reached (2**29: two of them add up to less
than int32's maximum)."""

EAST, SOUTH, WEST, NORTH = 0, 1, 2, 3
DIRECTION_DROW = (0, 1, 0, -1)
DIRECTION_DCOL = (1, 0, -1, 0)
"""Cell step of a move in direction (or at heading) d: (row + DIRECTION_DROW[d], col + DIRECTION_DCOL[d])."""
ACTION_MODELS = ("grid4", "rotation")


class PlanningTimeout(RuntimeError):
    """A planner ran out of its time limit for the step before it had a plan (the robots wait)."""


@dataclass(frozen=True, eq=False)
class Graph:
    """Nodes and moves of a map (module docstring).

    Attributes:
        neighbors: int32 (n_nodes, 4), the node each slot's move leads to, -1 for none; read-only.
        free: bool (n_nodes,), True where a robot may stand; read-only.
        height: grid rows (0 for an adjacency graph).
        width: grid columns (0 for an adjacency graph).
    """

    neighbors: np.ndarray
    free: np.ndarray
    height: int = 0
    width: int = 0

    def __post_init__(self) -> None:
        nb = np.array(self.neighbors, dtype=np.int32)
        free = np.array(self.free, dtype=bool)
        for a in (nb, free):
            a.setflags(write=False)
        object.__setattr__(self, "neighbors", nb)
        object.__setattr__(self, "free", free)
        object.__setattr__(self, "height", int(self.height))
        object.__setattr__(self, "width", int(self.width))
        if nb.ndim != 2 or nb.shape[1] != 4 or nb.shape[0] == 0:
            raise ValueError(f"Graph: neighbors must be int (n_nodes, 4) with n_nodes >= 1, got shape {nb.shape}")
        n = nb.shape[0]
        if free.shape != (n,):
            raise ValueError(f"Graph: free must be bool ({n},), got shape {free.shape}")
        if self.height < 0 or self.width < 0 or (self.height == 0) != (self.width == 0):
            raise ValueError(f"Graph: height and width must both be positive (grid) or both 0, got {self.height}, {self.width}")
        if self.is_grid:
            if self.height * self.width != n:
                raise ValueError(f"Graph: a {self.height} x {self.width} grid has {self.height * self.width} nodes, not {n}")
            if not np.array_equal(nb, _grid_neighbors(free.reshape(self.height, self.width))):
                raise ValueError("Graph: a grid graph's neighbors must be the moves between its free cells (use grid_graph)")
            return
        if ((nb < -1) | (nb >= n)).any():
            raise ValueError(f"Graph: neighbors must be -1 or a node in 0..{n - 1}")
        u, d = np.nonzero(nb >= 0)
        v = nb[u, d]
        if (v == u).any():
            raise ValueError(f"Graph: node {int(u[v == u][0])} lists itself as a neighbour (waiting is always allowed)")
        if not (free[u] & free[v]).all():
            raise ValueError("Graph: a move leads from or into a blocked node")
        back = (nb[v] == u[:, None]).any(axis=1)
        if not back.all():
            i = int(np.flatnonzero(~back)[0])
            raise ValueError(f"Graph: the edge {int(u[i])} -> {int(v[i])} has no way back; edges must go both ways")

    @property
    def n_nodes(self) -> int:
        return self.neighbors.shape[0]

    @property
    def is_grid(self) -> bool:
        """True for a grid (the rotation model needs one)."""
        return self.width > 0

    def node(self, row: int, col: int) -> int:
        """The node of grid cell (row, col)."""
        if not self.is_grid or not (0 <= row < self.height and 0 <= col < self.width):
            raise ValueError(f"({row}, {col}) is not a cell of this graph")
        return row * self.width + col

    def cell(self, node: int) -> tuple[int, int]:
        """(row, col) of a grid node."""
        if not self.is_grid or not 0 <= node < self.n_nodes:
            raise ValueError(f"{node} is not a grid node of this graph")
        return divmod(int(node), self.width)


def _grid_neighbors(free: np.ndarray) -> np.ndarray:
    """int32 (H * W, 4): the grid moves between free cells in direction order, -1 for none."""
    h, w = free.shape
    idx = np.arange(h * w, dtype=np.int32).reshape(h, w)
    padded = np.pad(free, 1)  # the border is a wall
    out = np.empty((h, w, 4), dtype=np.int32)
    for d in range(4):
        dr, dc = DIRECTION_DROW[d], DIRECTION_DCOL[d]
        there = padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
        out[:, :, d] = np.where(free & there, idx + dr * w + dc, -1)
    return out.reshape(h * w, 4)


def grid_graph(free: np.ndarray) -> Graph:
    """The grid graph of ``free`` (bool (H, W), True where a robot may stand)."""
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2 or free.size == 0:
        raise ValueError(f"grid_graph: free must be a non-empty bool (H, W) array, got shape {free.shape}")
    return Graph(_grid_neighbors(free), free.ravel(), free.shape[0], free.shape[1])


def graph_from_adjacency(neighbors) -> Graph:
    """A non-grid graph from ``neighbors`` (int (n_nodes, k), k <= 4, -1 padding, or a list of
    lists of up to 4 nodes each); every node is free, edges must go both ways."""
    if isinstance(neighbors, np.ndarray):
        rows = [list(r) for r in neighbors.reshape(neighbors.shape[0], -1)]
    else:
        rows = [list(r) for r in neighbors]
    rows = [[int(v) for v in r if int(v) >= 0] for r in rows]
    if any(len(r) > 4 for r in rows):
        i = next(i for i, r in enumerate(rows) if len(r) > 4)
        raise ValueError(f"graph_from_adjacency: node {i} has {len(rows[i])} neighbours, at most 4 allowed")
    nb = np.full((len(rows), 4), -1, dtype=np.int32)
    for i, r in enumerate(rows):
        nb[i, :len(r)] = r
    return Graph(nb, np.ones(len(rows), dtype=bool))


def _check_goal(graph: Graph, goal) -> int:
    g = int(goal)
    if not 0 <= g < graph.n_nodes or not graph.free[g]:
        raise ValueError(f"goal {goal} is not a free node of the graph (0..{graph.n_nodes - 1})")
    return g


@numba.njit(cache=True)
def _fill_grid4(neighbors, goals, table, rows):
    """Row ``rows[i]`` of ``table`` (int32 (K, N)) := moves from every node to ``goals[i]``."""
    queue = np.empty(neighbors.shape[0], dtype=np.int64)
    for i in range(goals.shape[0]):
        out = table[rows[i]]
        out[:] = -1
        _bfs_into(neighbors, goals[i], out, queue)  # edges go both ways: from the goal = to it
        for v in range(out.shape[0]):
            if out[v] < 0:
                out[v] = UNREACHABLE


@numba.njit(cache=True)
def _fill_rotation(neighbors, goals, table, rows):
    """Row ``rows[i]`` of ``table`` (int32 (K, N, 4)) := rotation-model actions from every
    (node, heading) until standing on ``goals[i]``: a BFS backwards from the goal's 4 headings."""
    n = neighbors.shape[0]
    queue = np.empty(4 * n, dtype=np.int64)
    for i in range(goals.shape[0]):
        out = table[rows[i]]
        out[:, :] = -1
        tail = 0
        for h in range(4):
            out[goals[i], h] = 0
            queue[tail] = goals[i] * 4 + h
            tail += 1
        head = 0
        while head < tail:
            s = queue[head]
            head += 1
            v, h = s // 4, s % 4
            k = out[v, h] + 1
            # predecessors of (v, h): a turn at v (clockwise from h - 1, counter-clockwise from
            # h + 1), and a forward move at heading h from the cell behind v
            for j in range(3):
                u, hu = v, (h + 3) % 4
                if j == 1:
                    hu = (h + 1) % 4
                elif j == 2:
                    u, hu = np.int64(neighbors[v, (h + 2) % 4]), h
                if u >= 0 and out[u, hu] < 0 and (u == v or neighbors[u, hu] == v):
                    out[u, hu] = k
                    queue[tail] = u * 4 + hu
                    tail += 1
        for v in range(n):
            for h in range(4):
                if out[v, h] < 0:
                    out[v, h] = UNREACHABLE


def distances_to(graph: Graph, goal: int) -> np.ndarray:
    """int32 (n_nodes,): the fewest grid4 moves from every node to ``goal``, `UNREACHABLE` where
    none leads there (blocked nodes included)."""
    out = np.empty((1, graph.n_nodes), dtype=np.int32)
    _fill_grid4(graph.neighbors, np.array([_check_goal(graph, goal)], dtype=np.int64), out, np.zeros(1, np.int64))
    return out[0]


def rotation_distances_to(graph: Graph, goal: int) -> np.ndarray:
    """int32 (n_nodes, 4): the fewest rotation-model actions (forward, turn) from every
    (node, heading) until the robot stands on ``goal`` facing any way; `UNREACHABLE` where none
    leads there. Grid graphs only."""
    if not graph.is_grid:
        raise ValueError("the rotation model needs a grid graph (an adjacency graph has no headings)")
    out = np.empty((1, graph.n_nodes, 4), dtype=np.int32)
    _fill_rotation(graph.neighbors, np.array([_check_goal(graph, goal)], dtype=np.int64), out, np.zeros(1, np.int64))
    return out[0]


class DistanceCache:
    """Distance tables of many goals, bounded, least recently used out (for lifelong goals).

    ``slots(goals)`` makes sure every goal's table is held (computing the missing ones in one
    compiled call) and returns, for each goal, the row of `table` that holds it, so a compiled
    planner reads ``table[slot[i], v]`` (grid4) or ``table[slot[i], v, h]`` (rotation) without
    copying. `table` may be reallocated by `slots`: read it after the call.

    Args:
        graph: the graph.
        action_model: "grid4" (tables `distances_to`) or "rotation" (`rotation_distances_to`).
        max_bytes: memory bound of the tables (256 MiB by default); at least one table is held,
            and one `slots` call that names more distinct goals than fit holds them all.
    """

    def __init__(self, graph: Graph, action_model: str = "grid4", max_bytes: int = 256 * 2**20) -> None:
        if action_model not in ACTION_MODELS:
            raise ValueError(f"action_model must be one of {ACTION_MODELS}, got {action_model!r}")
        if action_model == "rotation" and not graph.is_grid:
            raise ValueError("the rotation model needs a grid graph (an adjacency graph has no headings)")
        self.graph = graph
        self.action_model = action_model
        self._row_shape = (graph.n_nodes,) if action_model == "grid4" else (graph.n_nodes, 4)
        self.capacity = max(1, int(max_bytes) // (4 * int(np.prod(self._row_shape))))
        self.table = np.empty((0,) + self._row_shape, dtype=np.int32)
        self._slot_of: OrderedDict[int, int] = OrderedDict()  # goal -> row, least recent first
        self.hits = 0  # distinct goals of a `slots` call found held, and computed
        self.misses = 0

    def __len__(self) -> int:
        return len(self._slot_of)

    def __contains__(self, goal) -> bool:
        return int(goal) in self._slot_of

    def _grow(self, rows_needed: int) -> None:
        if rows_needed <= self.table.shape[0]:
            return
        size = max(rows_needed, min(max(self.capacity, rows_needed), max(16, 2 * self.table.shape[0])))
        bigger = np.empty((size,) + self._row_shape, dtype=np.int32)
        bigger[: self.table.shape[0]] = self.table
        self.table = bigger

    def slots(self, goals) -> np.ndarray:
        """int64 (len(goals),): the row of `table` holding each goal's distances."""
        goals = np.asarray(goals, dtype=np.int64).ravel()
        if goals.size and (goals.min() < 0 or goals.max() >= self.graph.n_nodes or not self.graph.free[goals].all()):
            bad = next(int(g) for g in goals if not (0 <= g < self.graph.n_nodes) or not self.graph.free[g])
            raise ValueError(f"goal {bad} is not a free node of the graph (0..{self.graph.n_nodes - 1})")
        unique = np.unique(goals)
        wanted = set(unique.tolist())
        missing = []
        for g in unique.tolist():
            if g in self._slot_of:
                self._slot_of.move_to_end(g)
                self.hits += 1
            else:
                missing.append(g)
        self.misses += len(missing)
        if missing:
            limit = max(self.capacity, len(wanted))
            free_rows = list(range(len(self._slot_of), min(limit, len(self._slot_of) + len(missing))))
            while len(free_rows) < len(missing):  # evict the least recent goal not asked for now
                old = next(g for g in self._slot_of if g not in wanted)
                free_rows.append(self._slot_of.pop(old))
            self._grow(max(free_rows) + 1)
            rows = np.array(free_rows, dtype=np.int64)
            fill = _fill_grid4 if self.action_model == "grid4" else _fill_rotation
            fill(self.graph.neighbors, np.array(missing, dtype=np.int64), self.table, rows)
            for g, r in zip(missing, free_rows):
                self._slot_of[g] = r
        slot_of = self._slot_of
        return np.array([slot_of[g] for g in goals.tolist()], dtype=np.int64)

    def get(self, goal) -> np.ndarray:
        """The distance table of one goal (a read-only copy)."""
        out = self.table[self.slots([goal])[0]].copy()
        out.setflags(write=False)
        return out
