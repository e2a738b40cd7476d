"""Tours of many targets under the cost the reward encodes (length and turns), beyond the tabular MDP.

The MDP's visited set doubles the state space with every target; a tour of tens of targets needs
another decomposition. A tour is a sequence of legs between poses, a leg the cheapest way from one
pose (cell, heading) to a target cell with a given arrival heading, on the pose graph of the MDP
(forward one cell: ``forward_cost``; a 90-degree turn in place: ``turn_cost``). Every complete
path of the MDP splits at the first visits of its targets into such legs, and every sequence of
legs visits every target, so the cheapest sequence of legs over all visiting orders and arrival
headings costs exactly the MDP's optimum (`qlmujoco.exact`): the arrival heading is in the state
because the next leg's turns depend on it.

* ``exact`` (up to `MAX_EXACT_TARGETS` targets): dynamic programming over (targets visited, last
  target, arrival heading), computed once per map backwards from the full set (Held and Karp 1962;
  Bellman 1962), so a start needs one pose-graph Dijkstra from its pose and a minimum over 4K
  entries. 2**K * K * 4 values: 33 MB at 16 targets.
* ``routing`` (any number): the same legs as a generalised travelling-salesman problem, one node
  per (target, arrival heading), one node of each target to be visited (a disjunction), an open
  path from the start, solved by OR-Tools' routing solver (guided local search, stopped after
  `ROUTING_SOLUTION_LIMIT` solutions, so that the same map and start give the same tour on any
  machine; `ROUTING_TIME_CAP_S` only guards against a runaway search; Google OR-Tools,
  https://developers.google.com/optimization/routing). A heuristic: its tours cost at least the
  optimum; the scaling study measures how much more where both run. OR-Tools is an optional
  dependency (``pip install -e ".[routing]"``).

Legs are rebuilt from Dijkstra's parents, and the path stops where its last target is first
reached, as the MDP's episode does. Costs in the routing solver are integers (the costs times
`ROUTING_COST_SCALE`, rounded); the path's cost is measured on the path itself.

References:
    Held and Karp (1962), "A dynamic programming approach to sequencing problems", J. SIAM 10(1).
    Bellman (1962), "Dynamic programming treatment of the travelling salesman problem", J. ACM 9(1).
    Noon and Bean (1993), "An efficient transformation of the generalized traveling salesman
    problem", INFOR 31(1) (one node per option of a target, one option visited).
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass, replace

import numba
import numpy as np

from .exact import walk_back_actions
from .grid import HEADING_DCOL, HEADING_DROW, GridMap
from .mdp import N_HEADINGS, RewardWeights
from .path import Path, Pose, path_from_actions

MAX_EXACT_TARGETS = 16
"""Most targets the exact dynamic programme takes (2**16 * 16 * 4 float64 = 33 MB)."""
ROUTING_SOLUTION_LIMIT = 100
"""Solutions the routing solver's guided local search goes through per plan (deterministic, unlike
a time limit): about 0.1 s at 6 targets, 1.6 s at 32 on a 20 x 20 warehouse here; at 12 targets it
found the exact optimum from every start tried."""
ROUTING_TIME_CAP_S = 60.0
"""Wall-time cap of one routing search, s: a guard, not a setting (it makes the result depend on
the machine if it is ever reached)."""
ROUTING_COST_SCALE = 1000
"""Leg costs are given to the routing solver as round(cost * this) integers."""
METHODS = ("auto", "exact", "routing")

_DROW = np.array(HEADING_DROW, dtype=np.int64)
_DCOL = np.array(HEADING_DCOL, dtype=np.int64)


class RoutingUnavailable(RuntimeError):
    """The routing solver (OR-Tools) is not installed; the message says how to install it."""


@numba.njit(cache=True)
def pose_dijkstra(obstacles, row, col, heading, forward_cost, turn_cost):
    """Cheapest cost from pose (row, col, heading) to every pose of the grid.

    Pose index ``(r * cols + c) * 4 + h``. Returns (dist float64 (rows*cols*4,), inf where
    unreachable; parent int64, the previous pose, -1 at the start and where unreachable;
    action int8, the action into each pose: 0 forward, 1 left, 2 right).
    """
    rows, cols = obstacles.shape
    if not (0 <= row < rows and 0 <= col < cols and 0 <= heading < 4):
        raise ValueError("pose_dijkstra: start pose outside the grid")
    n = rows * cols * 4
    dist = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    action = np.zeros(n, dtype=np.int8)
    s0 = (row * cols + col) * 4 + heading
    dist[s0] = 0.0
    heap = [(0.0, np.int64(s0))]
    while len(heap) > 0:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        cell, h = s // 4, s % 4
        r, c = cell // cols, cell % cols
        for a in range(3):
            if a == 0:
                r2, c2 = r + _DROW[h], c + _DCOL[h]
                if not (0 <= r2 < rows and 0 <= c2 < cols) or obstacles[r2, c2]:
                    continue
                s2 = (r2 * cols + c2) * 4 + h
                d2 = d + forward_cost
            else:
                h2 = (h + 1) % 4 if a == 1 else (h + 3) % 4
                s2 = cell * 4 + h2
                d2 = d + turn_cost
            if d2 < dist[s2]:
                dist[s2] = d2
                parent[s2] = s
                action[s2] = a
                heapq.heappush(heap, (d2, np.int64(s2)))
    return dist, parent, action


@numba.njit(cache=True)
def _held_karp(legs, k):
    """value[mask, j, h]: cheapest cost of visiting the targets outside ``mask`` from an arrival
    at target j with heading h, ``mask`` holding j (inf for masks without j). ``legs`` is
    (4k, 4k): legs[4i + h, 4j + h2] the cheapest leg from target i, heading h, to target j
    arriving with heading h2."""
    n_masks = 1 << k
    full = n_masks - 1
    value = np.full((n_masks, k, 4), np.inf)
    for j in range(k):
        for h in range(4):
            value[full, j, h] = 0.0
    for mask in range(full - 1, 0, -1):
        for j in range(k):
            if not (mask >> j) & 1:
                continue
            for h in range(4):
                best = np.inf
                a = 4 * j + h
                for i in range(k):
                    if (mask >> i) & 1:
                        continue
                    nxt = mask | (1 << i)
                    for h2 in range(4):
                        v = legs[a, 4 * i + h2] + value[nxt, i, h2]
                        if v < best:
                            best = v
                value[mask, j, h] = best
    return value


@dataclass(frozen=True, eq=False)
class TourPlanner:
    """Everything a map's tours need, computed once (`prepare_tour`).

    Attributes:
        grid_map, weights: the map and the reward weights whose costs the tours minimise.
        method: ``exact`` or ``routing``.
        legs: float64 (4K, 4K), the cheapest leg between target poses (see `_held_karp`).
        value: the exact programme's table (2**K, K, 4), or None for ``routing``.
        solution_limit: the routing solver's solutions per plan.
    """

    grid_map: GridMap
    weights: RewardWeights
    method: str
    legs: np.ndarray
    value: np.ndarray | None
    solution_limit: int = ROUTING_SOLUTION_LIMIT

    def __call__(self, start: Pose) -> Path:
        return plan_tour(self, start)


def _target_poses(grid_map: GridMap) -> np.ndarray:
    """Pose index of every (target, heading), in order: int64 (4K,)."""
    cols = grid_map.cols
    return np.array([(r * cols + c) * 4 + h for r, c in grid_map.targets for h in range(N_HEADINGS)], dtype=np.int64)


def leg_costs(grid_map: GridMap, weights: RewardWeights) -> np.ndarray:
    """(4K, 4K) cheapest leg costs between the target poses (one pose-graph Dijkstra from each)."""
    poses = _target_poses(grid_map)
    legs = np.empty((poses.size, poses.size))
    for i, (r, c) in enumerate(grid_map.targets):
        for h in range(N_HEADINGS):
            dist, _, _ = pose_dijkstra(grid_map.obstacles, r, c, h, weights.forward_cost, weights.turn_cost)
            legs[4 * i + h] = dist[poses]
    return legs


def routing_available() -> bool:
    """True when OR-Tools' routing solver can be imported."""
    try:
        from ortools.constraint_solver import pywrapcp  # noqa: F401
    except ImportError:
        return False
    return True


def _check_routing() -> None:
    if not routing_available():
        raise RoutingUnavailable('the routing solver for tours beyond the exact programme needs OR-Tools: '
                                 'pip install -e ".[routing]" (or pip install ortools)')


def prepare_tour(grid_map: GridMap, weights: RewardWeights | str = "lars2023", method: str = "auto",
                 solution_limit: int = ROUTING_SOLUTION_LIMIT) -> TourPlanner:
    """A `TourPlanner` for ``grid_map``: ``exact`` up to `MAX_EXACT_TARGETS` targets, else
    ``routing`` (``auto``), or the one named.

    Raises:
        ValueError: an unknown method, non-positive costs, or ``exact`` beyond `MAX_EXACT_TARGETS`.
        RoutingUnavailable: ``routing`` is needed and OR-Tools is not installed.
    """
    if isinstance(weights, str):
        weights = RewardWeights.preset(weights)
    if method not in METHODS:
        raise ValueError(f"unknown tour method {method!r}; choose from {list(METHODS)}")
    if weights.forward_cost <= 0 or weights.turn_cost <= 0:
        raise ValueError("tours need positive forward and turn costs (step and turn rewards < 0)")
    k = grid_map.n_targets
    if method == "auto":
        method = "exact" if k <= MAX_EXACT_TARGETS else "routing"
    if isinstance(solution_limit, bool) or not isinstance(solution_limit, (int, np.integer)) or solution_limit < 1:
        raise ValueError(f"solution_limit must be a whole number of at least 1, got {solution_limit!r}")
    if method == "exact" and k > MAX_EXACT_TARGETS:
        raise ValueError(f"the exact tour programme takes at most {MAX_EXACT_TARGETS} targets, the map has {k}")
    if method == "routing":
        _check_routing()
    legs = leg_costs(grid_map, weights)
    value = _held_karp(legs, k) if method == "exact" else None
    return TourPlanner(grid_map, weights, method, legs, value, int(solution_limit))


def _order_exact(planner: TourPlanner, start_legs: np.ndarray, mask: int) -> list[tuple[int, int]]:
    """The (target, arrival heading) sequence of the cheapest tour from a start whose leg costs to
    the target poses are ``start_legs`` and whose visited set is ``mask``."""
    k, value, legs = planner.grid_map.n_targets, planner.value, planner.legs
    full = (1 << k) - 1
    order: list[tuple[int, int]] = []
    current = None
    while mask != full:
        best, choice = np.inf, None
        for i in range(k):
            if (mask >> i) & 1:
                continue
            for h in range(N_HEADINGS):
                step = start_legs[4 * i + h] if current is None else legs[current, 4 * i + h]
                v = step + value[mask | (1 << i), i, h]
                if v < best:
                    best, choice = v, (i, h)
        if choice is None or not np.isfinite(best):
            return []
        order.append(choice)
        mask |= 1 << choice[0]
        current = 4 * choice[0] + choice[1]
    return order


def _order_routing(planner: TourPlanner, start_legs: np.ndarray, mask: int) -> list[tuple[int, int]]:
    """The routing solver's (target, arrival heading) sequence (`_order_exact`'s arguments)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    todo = [i for i in range(planner.grid_map.n_targets) if not (mask >> i) & 1]
    nodes = [(i, h) for i in todo for h in range(N_HEADINGS)]
    finite = np.concatenate([start_legs[np.isfinite(start_legs)], planner.legs[np.isfinite(planner.legs)]])
    # "Never": more than any whole tour could cost, yet small enough for the solver's arithmetic.
    big = int(round((float(finite.max()) if finite.size else 1.0) * ROUTING_COST_SCALE)) * (len(todo) + 2) + 1
    n = 2 + len(nodes)  # 0: the start, 1: the end (reached from any target at no cost)

    def scaled(c: float) -> int:
        return int(round(c * ROUTING_COST_SCALE)) if np.isfinite(c) else big

    matrix = [[big] * n for _ in range(n)]
    for a, (i, h) in enumerate(nodes, start=2):
        matrix[0][a] = scaled(start_legs[4 * i + h])
        matrix[a][1] = 0
        for b, (j, h2) in enumerate(nodes, start=2):
            if j != i:
                matrix[a][b] = scaled(planner.legs[4 * i + h, 4 * j + h2])
    manager = pywrapcp.RoutingIndexManager(n, 1, [0], [1])
    routing = pywrapcp.RoutingModel(manager)
    transit = routing.RegisterTransitMatrix(matrix)
    routing.SetArcCostEvaluatorOfAllVehicles(transit)
    for t, i in enumerate(todo):
        routing.AddDisjunction([manager.NodeToIndex(2 + 4 * t + h) for h in range(N_HEADINGS)], big, 1)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.solution_limit = planner.solution_limit
    params.time_limit.FromMilliseconds(int(ROUTING_TIME_CAP_S * 1000))
    solution = routing.SolveWithParameters(params)
    if solution is None:
        return []
    order, index = [], solution.Value(routing.NextVar(routing.Start(0)))
    while not routing.IsEnd(index):
        order.append(nodes[manager.IndexToNode(index) - 2])
        index = solution.Value(routing.NextVar(index))
    return order if len(order) == len(todo) else []


def plan_tour(planner: TourPlanner, start: Pose) -> Path:
    """The tour from ``start`` (planner ``tour``): the visiting order and arrival headings by the
    planner's method, each leg the cheapest on the pose graph, stopped at the last first visit."""
    grid_map, w = planner.grid_map, planner.weights
    if not grid_map.is_free(start.cell):
        raise ValueError(f"start cell {start.cell} is not a free cell of {grid_map.name}")
    if start.heading not in range(N_HEADINGS):
        raise ValueError(f"start heading must be 0..3, got {start.heading}")
    failed = Path("tour", start, np.empty(0, dtype=np.int8),
                  np.array([[start.row, start.col, start.heading]], dtype=np.int64), 0, 0, None)
    if not grid_map.in_target_region(start.cell):
        return replace(failed, failure=f"start cell {start.cell} is cut off from the targets")
    k = grid_map.target_index(start.cell)
    mask = 0 if k is None else 1 << k
    dist, parent, action = pose_dijkstra(grid_map.obstacles, start.row, start.col, start.heading, w.forward_cost,
                                         w.turn_cost)
    poses = _target_poses(grid_map)
    order = (_order_exact if planner.method == "exact" else _order_routing)(planner, dist[poses], mask)
    if mask != (1 << grid_map.n_targets) - 1 and not order:
        return replace(failed, failure="no tour visits every target")
    pieces, pose0 = [], (start.row * grid_map.cols + start.col) * 4 + start.heading
    for n, (i, h) in enumerate(order):
        goal = int(poses[4 * i + h])
        if n > 0:
            r, c = grid_map.targets[order[n - 1][0]]
            dist, parent, action = pose_dijkstra(grid_map.obstacles, r, c, order[n - 1][1], w.forward_cost,
                                                 w.turn_cost)
            pose0 = int(poses[4 * order[n - 1][0] + order[n - 1][1]])
        pieces.append(walk_back_actions(parent, action, pose0, goal))
    actions = np.concatenate(pieces) if pieces else np.empty(0, dtype=np.int8)
    path = path_from_actions(grid_map, start, actions, "tour")
    return _stop_at_last_target(grid_map, path)


def _stop_at_last_target(grid_map: GridMap, path: Path) -> Path:
    """``path`` cut after the action at which every target has been visited (the MDP's terminal)."""
    full = (1 << grid_map.n_targets) - 1
    visited = 0
    for n, (r, c, _) in enumerate(path.poses):
        k = grid_map.target_index((int(r), int(c)))
        if k is not None:
            visited |= 1 << k
        if visited == full:
            if n == len(path.actions):
                return path
            return path_from_actions(grid_map, path.start, path.actions[:n], path.planner)
    return path
