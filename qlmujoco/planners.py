"""Multi-target planners. Every one takes a start `Pose` and returns a `Path`.

* ``ql``: greedy rollout of a trained Q-table (dissertation 2.2.2).
* ``dijkstra``, ``astar``, ``bfs``: the dissertation's greedy baselines: from the current cell go
  to the unvisited target nearest in straight-line distance, along a shortest 4-connected path
  found by that search, and repeat. Equally near targets go in order of the larger (row, col):
  this reproduces the published Dijkstra and BFS rows of Tables 2 and 3 exactly, where breaking
  ties by target number does not on map 2. A target crossed on the way counts as visited, as it
  does in the MDP. The path is executed from the start pose: the robot turns in place (the
  shorter way; a reversal is two left turns) before each move, so the initial rotation is part
  of the path.
* ``optimal``: the exact minimum of the cost the reward encodes (`exact.optimal_actions`).

On an 8-move MDP (`qlmujoco.diagonal`) every planner plans on the same action set: ``ql`` and
``optimal`` on its tables, the greedy baselines along 8-connected legs (`search.shortest_path8`: no
corner cutting; Dijkstra and A* shortest in length, a diagonal sqrt(2) cells; BFS fewest moves)
driven with 45-degree turns (`drive_cells` with 8 headings). Start poses then have 8 headings
(``Pose(row, col, heading, 8)``).

`planners_for` prepares all of them for one map, so that planning time excludes table loading and
graph building.
"""

from __future__ import annotations

from typing import Callable

import numba
import numpy as np

from .exact import optimal_actions, optimal_actions_from_costs
from .grid import GridMap
from .mdp import MDP, N_HEADINGS
from .path import Path, Pose
from .qlearning import ROLLOUT_COLLISION, ROLLOUT_OK, ROLLOUT_REASONS, check_q_shape, greedy_rollout
from .search import DCOL8, DROW8, SEARCHES, SEARCHES8, shortest_path

Planner = Callable[[Pose], Path]
PLANNER_NAMES = ("ql", "dijkstra", "astar", "bfs", "optimal")
DISPLAY_NAMES = {"ql": "QL", "dijkstra": "Dijkstra", "astar": "A*", "bfs": "BFS", "optimal": "Optimal",
                 "tour": "Tour"}


def _cut_off(grid_map: GridMap, start: Pose, n_headings: int = N_HEADINGS) -> str | None:
    if not grid_map.is_free(start.cell):
        raise ValueError(f"start cell {start.cell} is not a free cell of {grid_map.name}")
    if start.n_headings != n_headings:
        raise ValueError(f"start pose has {start.n_headings} headings, the {n_headings}-move planner needs "
                         f"Pose(row, col, heading, {n_headings})")
    if start.heading not in range(n_headings):
        raise ValueError(f"start heading must be 0..{n_headings - 1}, got {start.heading}")
    if not grid_map.in_target_region(start.cell):
        return f"start cell {start.cell} is cut off from the targets"
    return None


def _failed(planner: str, start: Pose, reason: str) -> Path:
    poses = np.array([[start.row, start.col, start.heading]], dtype=np.int64)
    return Path(planner, start, np.empty(0, dtype=np.int8), poses, 0, 0, reason)


@numba.njit(cache=True)
def _poses_of_states(states, n_masks, cols, n_headings=N_HEADINGS):
    """(row, col, heading) of each dense state index."""
    poses = np.empty((states.shape[0], 3), dtype=np.int64)
    for i in range(states.shape[0]):
        cell_heading = states[i] // n_masks
        poses[i, 0] = cell_heading // n_headings // cols
        poses[i, 1] = cell_heading // n_headings % cols
        poses[i, 2] = cell_heading % n_headings
    return poses


def _path_from_states(mdp: MDP, planner: str, start: Pose, actions, states, collisions, failure) -> Path:
    poses = _poses_of_states(states, mdp.n_masks, mdp.grid_map.cols, mdp.n_headings)
    return Path(planner, start, actions, poses, int(states[-1]) % mdp.n_masks, collisions, failure)


@numba.njit(cache=True)
def _ql_rollout(next_state, collision, terminal, q, s0, max_steps, n_masks, cols, n_headings=N_HEADINGS):
    """Greedy rollout of ``q`` from ``s0`` in one compiled call: (actions, poses, final state, status)."""
    states = np.empty(max_steps + 1, dtype=np.int64)
    actions = np.empty(max_steps, dtype=np.int8)
    n, status = greedy_rollout(next_state, collision, terminal, q, s0, max_steps, states, actions)
    return actions[:n].copy(), _poses_of_states(states[: n + 1], n_masks, cols, n_headings), states[n], status


def plan_ql(mdp: MDP, q: np.ndarray, start: Pose, max_steps: int = 200) -> Path:
    """Greedy rollout of ``q`` from ``start``; fails cleanly if the policy collides, cycles or
    runs past ``max_steps``.

    Raises:
        ValueError: ``q`` is not a (S, 3) table of ``mdp``, ``max_steps`` < 1, or the start pose
            is not a free cell with a heading 0..3.
    """
    check_q_shape(mdp, q)
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps must be an integer of at least 1, got {max_steps!r}")
    reason = _cut_off(mdp.grid_map, start, mdp.n_headings)
    if reason:
        return _failed("ql", start, reason)
    s0 = mdp.start_state(start.row, start.col, start.heading)
    actions, poses, final, status = _ql_rollout(
        mdp.next_state, mdp.collision, mdp.terminal, q, s0, max_steps, mdp.n_masks, mdp.grid_map.cols, mdp.n_headings
    )
    failure = None if status == ROLLOUT_OK else ROLLOUT_REASONS[status]
    return Path("ql", start, actions, poses, int(final) % mdp.n_masks, int(status == ROLLOUT_COLLISION), failure)


@numba.njit(cache=True)
def _greedy_tour(method, obstacles, targets, start_r, start_c):
    """Cells of the greedy nearest-target tour from (start_r, start_c), start included.
    Returns (cells (n, 2), ok)."""
    k = targets.shape[0]
    visited = np.zeros(k, dtype=np.bool_)
    chunks = [np.array([[start_r, start_c]], dtype=np.int64)]
    r, c = start_r, start_c
    for i in range(k):
        if targets[i, 0] == r and targets[i, 1] == c:
            visited[i] = True
    while not visited.all():
        best, best_d = -1, np.inf
        for i in range(k):
            if not visited[i]:
                d = (targets[i, 0] - r) ** 2 + (targets[i, 1] - c) ** 2
                if d < best_d or (
                    d == best_d and (targets[i, 0], targets[i, 1]) > (targets[best, 0], targets[best, 1])
                ):
                    best, best_d = i, d
        leg = shortest_path(method, obstacles, r, c, targets[best, 0], targets[best, 1])
        if leg.shape[0] == 0:
            return np.empty((0, 2), dtype=np.int64), False
        for j in range(1, leg.shape[0]):
            for i in range(k):
                if targets[i, 0] == leg[j, 0] and targets[i, 1] == leg[j, 1]:
                    visited[i] = True
        chunks.append(leg[1:])
        r, c = targets[best, 0], targets[best, 1]
    n = 0
    for ch in chunks:
        n += ch.shape[0]
    out = np.empty((n, 2), dtype=np.int64)
    n = 0
    for ch in chunks:
        out[n : n + ch.shape[0]] = ch
        n += ch.shape[0]
    return out, True


@numba.njit(cache=True)
def drive_cells(cells, heading, n_headings=4):
    """Actions and poses that drive through consecutive ``cells`` from ``heading``, turning in
    place before each move the shorter way, one turn action a 360 / ``n_headings`` degree step
    (left on a reversal). ``n_headings`` 4: 4-connected cells, a turn 90 degrees (left for +90
    and 180, right for -90); 8: 8-connected cells (`search.DROW8`), a turn 45 degrees.

    Raises:
        ValueError: ``cells`` is empty, or two consecutive cells are not neighbours.
    """
    n = cells.shape[0]
    if n == 0:
        raise ValueError("drive_cells: no cells")
    stride = 8 // n_headings
    actions = np.empty((n_headings // 2 + 1) * n, dtype=np.int8)
    poses = np.empty((actions.shape[0] + 1, 3), dtype=np.int64)
    poses[0, 0], poses[0, 1], poses[0, 2] = cells[0, 0], cells[0, 1], heading
    m = 0
    h = heading
    for j in range(1, n):
        dr, dc = cells[j, 0] - cells[j - 1, 0], cells[j, 1] - cells[j - 1, 1]
        want = -1
        for k in range(n_headings):
            if DROW8[k * stride] == dr and DCOL8[k * stride] == dc:
                want = k
        if want < 0:
            if n_headings == 4:
                raise ValueError("drive_cells: consecutive cells are not 4-neighbours")
            raise ValueError("drive_cells: consecutive cells are not 8-neighbours")
        diff = (want - h) % n_headings
        left = 2 * diff <= n_headings
        for _ in range(diff if left else n_headings - diff):
            actions[m] = 1 if left else 2
            h = (h + 1) % n_headings if left else (h + n_headings - 1) % n_headings
            m += 1
            poses[m, 0], poses[m, 1], poses[m, 2] = cells[j - 1, 0], cells[j - 1, 1], h
        actions[m] = 0
        m += 1
        poses[m, 0], poses[m, 1], poses[m, 2] = cells[j, 0], cells[j, 1], h
    return actions[:m].copy(), poses[: m + 1].copy()


def plan_greedy(grid_map: GridMap, start: Pose, search: str = "dijkstra", moves: int = 4) -> Path:
    """The greedy nearest-target baseline, legs found by ``search`` (``dijkstra``, ``astar``, ``bfs``),
    4-connected, or 8-connected with ``moves=8`` (then ``start`` has 8 headings)."""
    if search not in SEARCHES:
        raise ValueError(f"unknown search {search!r}; choose from {sorted(SEARCHES)}")
    reason = _cut_off(grid_map, start, moves)
    if reason:
        return _failed(search, start, reason)
    targets = np.asarray(grid_map.targets, dtype=np.int64)
    method = SEARCHES[search] if moves == 4 else SEARCHES8[search]
    cells, ok = _greedy_tour(method, grid_map.obstacles, targets, start.row, start.col)
    if not ok:
        return _failed(search, start, "a target cannot be reached")
    actions, poses = drive_cells(cells, start.heading, moves)
    return Path(search, start, actions, poses, (1 << grid_map.n_targets) - 1, 0, None)


def plan_optimal(mdp: MDP, start: Pose, cost_to_go: np.ndarray | None = None) -> Path:
    """The minimum-cost path from ``start`` under the MDP's reward weights: a Dijkstra search from
    ``start``, or, given ``cost_to_go`` (`exact.optimal_costs`, one backward pass for every start),
    a walk along it (`exact.optimal_actions_from_costs`; the same cost). The eight-move MDP, whose costs are
    a table per action, is searched per start whatever ``cost_to_go`` says: the walk would cost the
    same, but it may pick another of several equal-cost paths, and the diagonal study's records
    were made with the search (switching is a re-run of that study)."""
    reason = _cut_off(mdp.grid_map, start, mdp.n_headings)
    if reason:
        return _failed("optimal", start, reason)
    s0 = mdp.start_state(start.row, start.col, start.heading)
    if cost_to_go is None or mdp.action_cost is not None:
        actions, cost = optimal_actions(mdp, s0)
    else:
        actions, cost = optimal_actions_from_costs(mdp, cost_to_go, s0)
    if not np.isfinite(cost):
        return _failed("optimal", start, "no path visits every target")
    states = np.empty(len(actions) + 1, dtype=np.int64)
    states[0] = s0
    for i, a in enumerate(actions):
        states[i + 1] = mdp.next_state[states[i], a]
    return _path_from_states(mdp, "optimal", start, actions, states, 0, None)


def planners_for(mdp: MDP, q: np.ndarray | None = None, max_steps: int = 200,
                 cost_to_go: np.ndarray | None = None) -> dict[str, Planner]:
    """Every planner prepared for ``mdp`` (``ql`` only when a Q-table ``q`` is given), keyed by
    name in `PLANNER_NAMES` order. ``optimal`` plans from ``cost_to_go`` where given (`plan_optimal`:
    a study planning from many starts computes `exact.optimal_costs` once), else by a search per start."""
    out: dict[str, Planner] = {}
    if q is not None:
        check_q_shape(mdp, q)
        out["ql"] = lambda start: plan_ql(mdp, q, start, max_steps)
    for search in ("dijkstra", "astar", "bfs"):
        out[search] = lambda start, search=search: plan_greedy(mdp.grid_map, start, search, mdp.moves)
    out["optimal"] = lambda start: plan_optimal(mdp, start, cost_to_go)
    return out
