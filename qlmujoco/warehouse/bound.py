"""The throughput upper bound of a lifelong run: each robot on its own, no congestion.

`upper_bound` returns how many tasks the fleet could finish in T steps if no robot ever had to
give way to another, computed from shortest distances (never from a planner), by assignment rule:

* ``"roundrobin"``: every robot's task sequence is known in advance (robot k's j-th task is task
  ``(j n + k) mod L``), so the bound is exact for a robot alone: the sum over robots of the tasks
  it finishes in T steps driving each leg by a shortest path. grid4: leg time
  ``max(1, d(previous goal, goal))`` (a task on the robot's own cell still takes one step: the
  start kit checks arrival after a move). rotation: a dynamic programme over the four headings,
  ``c_j[h]`` the earliest time the robot can stand on goal j facing h having finished tasks
  0..j, by a breadth-first search over (cell, heading) from the four states of goal j - 1 started
  at their times ``c_{j-1}[h]``; task j is finished at ``min_h c_j[h]``. Exact: the heading
  vector keeps every state a later leg could start from. With one robot the simulator reaches it
  exactly (the test of `qlmujoco.warehouse.lifelong`).
* ``"greedy"`` and ``"nearest"``: which robot does which task depends on timing, so the bound is
  a work bound. Each finished task costs its robot at least ``l_j`` steps: 1 plus nothing for a
  one-errand task whose cell is some start or some task's last cell, else ``max(1, m(e_1))``
  with ``m`` the grid distance to its first errand from the nearest start or last errand of any
  task, plus ``max(1, d(e_i, e_{i+1}))`` between its errands (grid distance: a lower bound of the
  rotation model's time too). Robots work in parallel, at most T steps each: the finished tasks'
  ``l_j`` sum to at most ``n T``. They are among the revealed tasks, a prefix of the stream of
  length at most finished + H, with H the tasks held unfinished at once (``n * reveal``
  greedy, ``int(reveal * n)`` nearest). So the bound is the largest m whose m smallest ``l_j``
  among the first ``m + H`` tasks sum to at most ``n T`` (and, greedy, at most the queue's length).
  Not exact: a robot's next task is not always the cheapest.
"""

from __future__ import annotations

import numba
import numpy as np

from qlmujoco.mapf.graph import UNREACHABLE, distances_to

INF = np.int64(1 << 40)


@numba.njit(cache=True)
def _grid_leg(neighbors, src, goal, dist, queue):
    """Fewest grid4 moves src -> goal (BFS, ``dist`` scratch of -1), UNREACHABLE if none."""
    if src == goal:
        return 0
    dist[:] = -1
    dist[src] = 0
    head, tail = 0, 1
    queue[0] = src
    while head < tail:
        v = queue[head]
        head += 1
        for d in range(4):
            u = neighbors[v, d]
            if u >= 0 and dist[u] < 0:
                dist[u] = dist[v] + 1
                if u == goal:
                    return dist[u]
                queue[tail] = u
                tail += 1
    return UNREACHABLE


@numba.njit(cache=True)
def _rotation_leg(neighbors, src, cost, goal, out, dist, queue):
    """out[h] := earliest time at (goal, h), leaving (src, h0) at time cost[h0], at least one action."""
    n = neighbors.shape[0]
    base = cost.min()
    for h in range(4):
        out[h] = INF
    if src == goal:  # one action: wait, or turn either way
        for h in range(4):
            out[h] = min(cost[h], cost[(h + 1) % 4], cost[(h + 3) % 4]) + 1
        return
    dist[:] = -1
    # level-by-level BFS from seeds that enter at their own times (offsets 0..3 after base)
    head, tail = 0, 0
    level = 0
    found = 0
    pending = 0
    for h in range(4):
        if cost[h] < INF:
            pending += 1
    while True:
        for h in range(4):
            if cost[h] < INF and cost[h] - base == level:
                pending -= 1
                if dist[src * 4 + h] < 0:
                    dist[src * 4 + h] = level
                    queue[tail] = src * 4 + h
                    tail += 1
        if head == tail and pending <= 0:
            break
        end = tail
        while head < end:
            s = queue[head]
            head += 1
            v, h = s // 4, s % 4
            nexts = (v * 4 + (h + 1) % 4, v * 4 + (h + 3) % 4, -1)
            u = neighbors[v, h]
            for k in range(3):
                t = nexts[k] if k < 2 else (u * 4 + h if u >= 0 else -1)
                if t >= 0 and dist[t] < 0:
                    dist[t] = level + 1
                    queue[tail] = t
                    tail += 1
                    if t // 4 == goal:
                        out[t % 4] = base + level + 1
                        found += 1
        level += 1
        if found == 4 or level > 4 * n + 8:
            break


@numba.njit(cache=True)
def _sequence_counts(neighbors, starts, goals_of, n_goals, steps, rotation):
    """Tasks each robot finishes alone within ``steps`` (module docstring, roundrobin)."""
    n_robots = starts.shape[0]
    n = neighbors.shape[0]
    counts = np.zeros(n_robots, dtype=np.int64)
    dist = np.empty(n * 4 if rotation else n, dtype=np.int64)
    queue = np.empty(n * 4 if rotation else n, dtype=np.int64)
    cost = np.empty(4, dtype=np.int64)
    out = np.empty(4, dtype=np.int64)
    for k in range(n_robots):
        pos = starts[k]
        t = np.int64(0)
        cost[:] = INF
        cost[0] = 0  # every robot starts facing east
        for j in range(n_goals[k]):
            g = goals_of[k, j]
            if rotation:
                _rotation_leg(neighbors, pos, cost, g, out, dist, queue)
                done = out.min()
                cost[:] = out
            else:
                done = t + max(1, _grid_leg(neighbors, pos, g, dist, queue))
                t = done
            if done > steps:
                break
            counts[k] += 1
            pos = g
    return counts


def roundrobin_bound(graph, starts: np.ndarray, tasks, steps: int, action_model: str) -> np.ndarray:
    """Per robot, the tasks it finishes alone in ``steps`` under the round-robin rule (exact)."""
    n = starts.shape[0]
    cells = np.array([t[0] for t in tasks], dtype=np.int64)
    per_robot = steps + 1  # each task takes at least one step
    j = np.arange(per_robot)
    goals = cells[(j[None, :] * n + np.arange(n)[:, None]) % cells.shape[0]]
    return _sequence_counts(graph.neighbors.astype(np.int64), starts.astype(np.int64), goals,
                            np.full(n, per_robot, dtype=np.int64), np.int64(steps), action_model == "rotation")


def _multi_source(graph, sources: np.ndarray) -> np.ndarray:
    """Grid distance from the nearest of ``sources`` to every node."""
    best = np.full(graph.n_nodes, UNREACHABLE, dtype=np.int64)
    for s in np.unique(sources):
        np.minimum(best, distances_to(graph, int(s)), out=best)
    return best


def task_costs(graph, starts: np.ndarray, tasks) -> np.ndarray:
    """``l_j`` of every task (module docstring, greedy and nearest)."""
    lasts = np.unique([t[-1] for t in tasks])
    near = _multi_source(graph, np.concatenate([starts, lasts]))
    pairs = {}
    out = np.empty(len(tasks), dtype=np.int64)
    for j, t in enumerate(tasks):
        c = max(1, int(near[t[0]]))
        for a, b in zip(t[:-1], t[1:]):
            if (a, b) not in pairs:
                pairs[(a, b)] = int(distances_to(graph, b)[a])
            c += max(1, pairs[(a, b)])
        out[j] = c
    return out


def work_bound(costs: np.ndarray, n: int, steps: int, held: int, cyclic: bool) -> int:
    """Largest m: the m smallest costs among the first m + held tasks sum to at most n * steps."""
    budget = n * steps
    limit = budget if cyclic else min(budget, costs.shape[0])

    def feasible(m: int) -> bool:
        if m == 0:
            return True
        window = m + held
        if cyclic:
            reps = -(-window // costs.shape[0])
            seq = np.tile(costs, reps)[:window]
        else:
            seq = costs[:min(window, costs.shape[0])]
            if seq.shape[0] < m:
                return False
        return int(np.partition(seq, m - 1)[:m].sum()) <= budget

    lo, hi = 0, limit
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if feasible(mid):
            lo = mid
        else:
            hi = mid - 1
    return lo


def upper_bound(problem, graph, starts: np.ndarray, steps: int, action_model: str) -> tuple[int, str]:
    """(tasks, how): the bound on tasks finished in ``steps`` by the robots at ``starts``."""
    n = starts.shape[0]
    if problem.assignment == "roundrobin":
        return int(roundrobin_bound(graph, starts, problem.tasks, steps, action_model).sum()), \
            f"exact alone, {action_model}: each robot's known task sequence by shortest legs"
    held = n * int(problem.reveal) if problem.assignment == "greedy" else int(problem.reveal * n)
    costs = task_costs(graph, starts, problem.tasks)
    return work_bound(costs, n, steps, held, cyclic=problem.assignment == "nearest"), \
        "work bound: finished tasks' least costs sum to at most n T, within the revealed prefix"
