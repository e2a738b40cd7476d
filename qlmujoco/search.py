"""Shortest paths between two cells of an occupancy grid: BFS, Dijkstra and A*, 4- or 8-connected.

4-connected (the dissertation's orthogonal model, `shortest_path`): every move costs one cell.
8-connected (the diagonal action model, `qlmujoco.diagonal`, `shortest_path8`): a diagonal costs
sqrt(2) cells and may not cut a corner (`can_step8`); BFS counts moves. Neighbours are expanded
in heading order (+x, +y, -x, -y; with diagonals, +x, the diagonal between +x and +y, +y, ...),
so ties are broken the same way by all three, and the 4-connected searches are the 8-connected
ones with every other heading skipped (``stride`` 2). Each search is compiled with numba and
returns the cells of the path from ``start`` to ``goal`` inclusive, as an int64 array (n, 2),
empty when the goal cannot be reached. A start or goal outside the grid raises ValueError.

References:
    Moore (1959), "The shortest path through a maze" (breadth-first search).
    Dijkstra (1959), "A note on two problems in connexion with graphs".
    Hart, Nilsson and Raphael (1968), "A formal basis for the heuristic determination of minimum
    cost paths" (A*).
"""

from __future__ import annotations

import heapq

import numba
import numpy as np

DROW8 = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
DCOL8 = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)
"""Cell step of the eight headings, 45 degrees apart counter-clockwise from +x (row + 1): even
headings are the four of `DROW`/`DCOL` (heading 2k here is heading k there), odd ones diagonal."""
DROW = DROW8[::2].copy()
DCOL = DCOL8[::2].copy()
"""Cell step of the four headings +x, +y, -x, -y (row + 1, col + 1, row - 1, col - 1)."""
SQRT2 = float(np.sqrt(2.0))

BFS, DIJKSTRA, ASTAR = 0, 1, 2
SEARCHES = {"bfs": BFS, "dijkstra": DIJKSTRA, "astar": ASTAR}
BFS8, DIJKSTRA8, ASTAR8 = 3, 4, 5
SEARCHES8 = {"bfs": BFS8, "dijkstra": DIJKSTRA8, "astar": ASTAR8}
"""The 8-connected searches by name, for `shortest_path` (no corner cutting, see `can_step8`)."""


@numba.njit(cache=True)
def _check_cells(obstacles, start_r, start_c, goal_r, goal_c):
    """Raise ValueError when the start or goal cell lies outside the grid (compiled code does not
    check indices itself)."""
    rows, cols = obstacles.shape
    if not (0 <= start_r < rows and 0 <= start_c < cols):
        raise ValueError("shortest path: start cell outside the grid")
    if not (0 <= goal_r < rows and 0 <= goal_c < cols):
        raise ValueError("shortest path: goal cell outside the grid")


@numba.njit(cache=True)
def _walk_back(parent, cols, start_id, goal_id):
    n = 1
    node = goal_id
    while node != start_id:
        node = parent[node]
        n += 1
    out = np.empty((n, 2), dtype=np.int64)
    node = goal_id
    for i in range(n - 1, -1, -1):
        out[i, 0] = node // cols
        out[i, 1] = node % cols
        if i > 0:
            node = parent[node]
    return out


@numba.njit(cache=True)
def can_step8(obstacles, r, c, k):
    """True when a move from free cell (r, c) along heading ``k`` (0..7) stays on the grid, enters
    a free cell and, for a diagonal, cuts past two free cells: (r + dr, c) and (r, c + dc)."""
    rows, cols = obstacles.shape
    r2, c2 = r + DROW8[k], c + DCOL8[k]
    if not (0 <= r2 < rows and 0 <= c2 < cols) or obstacles[r2, c2]:
        return False
    return k % 2 == 0 or not (obstacles[r2, c] or obstacles[r, c2])


@numba.njit(cache=True)
def _bfs(obstacles, start_r, start_c, goal_r, goal_c, stride):
    """Breadth-first search over the headings 0, stride, 2 stride, ... of `DROW8`: the first time
    the goal is dequeued, the path has the fewest moves (a diagonal counts one)."""
    rows, cols = obstacles.shape
    parent = np.full(rows * cols, -1, dtype=np.int64)
    queue = np.empty(rows * cols, dtype=np.int64)
    start_id, goal_id = start_r * cols + start_c, goal_r * cols + goal_c
    parent[start_id] = start_id
    queue[0] = start_id
    head, tail = 0, 1
    while head < tail:
        node = queue[head]
        head += 1
        if node == goal_id:
            return _walk_back(parent, cols, start_id, goal_id)
        r, c = node // cols, node % cols
        for k in range(0, 8, stride):
            if can_step8(obstacles, r, c, k):
                nxt = (r + DROW8[k]) * cols + c + DCOL8[k]
                if parent[nxt] == -1:
                    parent[nxt] = node
                    queue[tail] = nxt
                    tail += 1
    return np.empty((0, 2), dtype=np.int64)


@numba.njit(cache=True)
def _weighted(obstacles, start_r, start_c, goal_r, goal_c, stride, heuristic):
    """Dijkstra's algorithm (``heuristic`` False) or A* (True) with a binary heap over the headings
    0, stride, 2 stride, ... of `DROW8`, a move of length 1 and a diagonal of sqrt(2) cells. A*'s
    heuristic is the Manhattan distance for 4-connected moves (stride 2) and the octile distance
    for 8-connected ones, each admissible and consistent for its moves, so a node is final when
    first dequeued. Heap entries are (f, -g, node): among equal f, deeper nodes first."""
    rows, cols = obstacles.shape
    g = np.full(rows * cols, np.inf)
    parent = np.full(rows * cols, -1, dtype=np.int64)
    closed = np.zeros(rows * cols, dtype=np.bool_)
    start_id, goal_id = start_r * cols + start_c, goal_r * cols + goal_c
    g[start_id] = 0.0
    parent[start_id] = start_id
    heap = [(0.0, 0.0, start_id)]
    while len(heap) > 0:
        _, neg_g, node = heapq.heappop(heap)
        if closed[node]:
            continue
        closed[node] = True
        if node == goal_id:
            return _walk_back(parent, cols, start_id, goal_id)
        r, c = node // cols, node % cols
        for k in range(0, 8, stride):
            if can_step8(obstacles, r, c, k):
                r2, c2 = r + DROW8[k], c + DCOL8[k]
                nxt = r2 * cols + c2
                g2 = g[node] + (1.0 if k % 2 == 0 else SQRT2)
                if g2 < g[nxt]:
                    g[nxt] = g2
                    parent[nxt] = node
                    h = 0.0
                    if heuristic:
                        a, b = abs(r2 - goal_r), abs(c2 - goal_c)
                        h = float(a + b) if stride == 2 else float(max(a, b) - min(a, b)) + SQRT2 * min(a, b)
                    heapq.heappush(heap, (g2 + h, -g2, nxt))
    return np.empty((0, 2), dtype=np.int64)


@numba.njit(cache=True)
def bfs(obstacles, start_r, start_c, goal_r, goal_c):
    """Breadth-first search, 4-connected: the first time the goal is dequeued, the path is shortest."""
    _check_cells(obstacles, start_r, start_c, goal_r, goal_c)
    return _bfs(obstacles, start_r, start_c, goal_r, goal_c, 2)


@numba.njit(cache=True)
def dijkstra(obstacles, start_r, start_c, goal_r, goal_c):
    """Dijkstra's algorithm with a binary heap, unit edge costs, 4-connected."""
    _check_cells(obstacles, start_r, start_c, goal_r, goal_c)
    return _weighted(obstacles, start_r, start_c, goal_r, goal_c, 2, False)


@numba.njit(cache=True)
def astar(obstacles, start_r, start_c, goal_r, goal_c):
    """A* with the Manhattan distance, 4-connected (heap entries (f, -g, node): among equal f,
    deeper nodes first)."""
    _check_cells(obstacles, start_r, start_c, goal_r, goal_c)
    return _weighted(obstacles, start_r, start_c, goal_r, goal_c, 2, True)


@numba.njit(cache=True)
def shortest_path(method, obstacles, start_r, start_c, goal_r, goal_c):
    """Dispatch to `bfs`, `dijkstra` or `astar` by ``method`` (BFS, DIJKSTRA, ASTAR), or to
    `shortest_path8` (BFS8, DIJKSTRA8, ASTAR8: the 8-connected searches)."""
    if method >= BFS8:
        return shortest_path8(method, obstacles, start_r, start_c, goal_r, goal_c)
    if method == BFS:
        return bfs(obstacles, start_r, start_c, goal_r, goal_c)
    if method == DIJKSTRA:
        return dijkstra(obstacles, start_r, start_c, goal_r, goal_c)
    return astar(obstacles, start_r, start_c, goal_r, goal_c)


@numba.njit(cache=True)
def shortest_path8(method, obstacles, start_r, start_c, goal_r, goal_c):
    """Shortest 8-connected path by ``method`` (BFS8: fewest moves; DIJKSTRA8, ASTAR8: shortest
    in length, a diagonal sqrt(2) cells), no corner cutting; cells as `shortest_path` returns."""
    _check_cells(obstacles, start_r, start_c, goal_r, goal_c)
    if method == BFS8:
        return _bfs(obstacles, start_r, start_c, goal_r, goal_c, 1)
    return _weighted(obstacles, start_r, start_c, goal_r, goal_c, 1, method == ASTAR8)
