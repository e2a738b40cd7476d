"""Exact solutions of the multi-goal MDP: the minimum-cost path and value iteration.

`optimal_actions` runs Dijkstra's algorithm over the MDP's own state graph (cell, heading, visited
set), with the costs the reward encodes: a forward move costs ``-step``, a turn
``-(step + turn)``. Every target's reward is collected exactly once on any complete path, so
minimising this cost maximises the undiscounted return: visiting order and turns are optimised
together. This is the comparison the dissertation's section 4.1 asks for (Dijkstra combined with a
travelling-salesman solver), solved exactly because the product graph is small (10,240 states on
a 16 x 10 map with 4 targets).

`optimal_costs` gives the same minimum for every state at once: one Dijkstra pass backwards from
the terminal states over the reversed state graph (every start of a study in one pass), and
`optimal_actions_from_costs` plans from any start by following that cost-to-go forward.

Every search reads the cost of action ``a`` in state ``s`` from one table (`action_costs`): the
orthogonal model's two constants as one row shared by every state, or an 8-move MDP's
(`qlmujoco.diagonal`) ``action_cost`` table, whose forward cost depends on the move (sqrt(2) for
a diagonal, plus the near-obstacle penalty).

`value_iteration` computes the optimal discounted Q-function of the same tables, the fixed point
Q-learning converges to.

References:
    Dijkstra (1959), "A note on two problems in connexion with graphs".
    Bellman (1957), "Dynamic Programming"; Sutton and Barto (2018), "Reinforcement Learning:
    An Introduction", 2nd ed., section 4.4 (value iteration).
"""

from __future__ import annotations

import heapq

import numba
import numpy as np

from .mdp import MDP


@numba.njit(cache=True)
def walk_back_actions(parent, parent_action, s0, goal):
    """The actions from state ``s0`` to ``goal`` along a search tree: ``parent[s]`` is the state
    before ``s`` and ``parent_action[s]`` the action taken there (int8, in order from ``s0``)."""
    count = 0
    s = goal
    while s != s0:
        s = parent[s]
        count += 1
    actions = np.empty(count, dtype=np.int8)
    s = goal
    for i in range(count - 1, -1, -1):
        actions[i] = parent_action[s]
        s = parent[s]
    return actions


@numba.njit(cache=True)
def _optimal_actions(next_state, collision, terminal, s0, cost):
    """Dijkstra from ``s0`` to the nearest terminal state, action ``a`` of state ``s`` costing
    ``cost[s * per_state, a]`` (`action_costs`). Returns (actions, cost); actions is empty and
    cost inf when no terminal state is reachable; ValueError when ``s0`` lies outside the tables."""
    n, n_actions = next_state.shape
    per_state = 1 if cost.shape[0] > 1 else 0
    if not 0 <= s0 < n:
        raise ValueError("optimal_actions: start state outside the MDP's tables")
    dist = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    parent_action = np.zeros(n, dtype=np.int8)
    dist[s0] = 0.0
    heap = [(0.0, np.int64(s0))]
    goal = -1
    while len(heap) > 0:
        d, s = heapq.heappop(heap)
        if d > dist[s]:
            continue
        if terminal[s]:
            goal = s
            break
        for a in range(n_actions):
            if collision[s, a]:
                continue
            s2 = next_state[s, a]
            d2 = d + cost[s * per_state, a]
            if d2 < dist[s2]:
                dist[s2] = d2
                parent[s2] = s
                parent_action[s2] = a
                heapq.heappush(heap, (d2, np.int64(s2)))
    if goal < 0:
        return np.empty(0, dtype=np.int8), np.inf
    return walk_back_actions(parent, parent_action, s0, goal), dist[goal]


def action_costs(mdp: MDP) -> np.ndarray:
    """The cost of each action, float64: the MDP's ``action_cost`` table (S, A) where it prices
    its actions one by one (moves=8), else one row (1, A) shared by every state: a forward move
    (action 0) ``weights.forward_cost``, a turn ``weights.turn_cost``. The kernels read action
    ``a`` of state ``s`` at ``[s * per_state, a]``, ``per_state`` 1 for a table, 0 for the row."""
    if mdp.weights.forward_cost <= 0 or mdp.weights.turn_cost <= 0:
        raise ValueError("the exact optimum needs positive forward and turn costs (step and turn rewards < 0)")
    if mdp.action_cost is not None:
        return np.ascontiguousarray(mdp.action_cost, dtype=np.float64)
    n_actions = mdp.next_state.shape[1]
    return np.array([[mdp.weights.forward_cost] + [mdp.weights.turn_cost] * (n_actions - 1)], dtype=np.float64)


def optimal_actions(mdp: MDP, s0: int) -> tuple[np.ndarray, float]:
    """Minimum-cost action sequence from state ``s0`` that visits every target.

    Returns:
        (actions int8 (n,), cost); cost is inf and actions empty when no such path exists.
    """
    return _optimal_actions(mdp.next_state, mdp.collision, mdp.terminal, int(s0), action_costs(mdp))


@numba.njit(cache=True)
def _optimal_costs(next_state, collision, terminal, cost):
    """Cost-to-go of every state: multi-source Dijkstra from the terminal states over the reversed
    edges (a non-colliding action of a non-terminal state is an edge to its next state), action
    ``a`` of state ``s`` costing ``cost[s * per_state, a]`` (`action_costs`)."""
    n, n_actions = next_state.shape
    per_state = 1 if cost.shape[0] > 1 else 0
    indegree = np.zeros(n + 1, dtype=np.int64)
    for s in range(n):
        if terminal[s]:
            continue
        for a in range(n_actions):
            if not collision[s, a]:
                indegree[next_state[s, a] + 1] += 1
    offsets = np.cumsum(indegree)
    fill = offsets[:-1].copy()
    pred = np.empty(offsets[-1], dtype=np.int32)
    pred_cost = np.empty(offsets[-1], dtype=np.float64)
    for s in range(n):
        if terminal[s]:
            continue
        for a in range(n_actions):
            if not collision[s, a]:
                t = next_state[s, a]
                pred[fill[t]] = s
                pred_cost[fill[t]] = cost[s * per_state, a]
                fill[t] += 1
    dist = np.full(n, np.inf)
    heap = [(0.0, np.int64(0))]
    heap.pop()
    for s in range(n):
        if terminal[s]:
            dist[s] = 0.0
            heap.append((0.0, np.int64(s)))
    while len(heap) > 0:
        d, t = heapq.heappop(heap)
        if d > dist[t]:
            continue
        for i in range(offsets[t], offsets[t + 1]):
            s = pred[i]
            d2 = d + pred_cost[i]
            if d2 < dist[s]:
                dist[s] = d2
                heapq.heappush(heap, (d2, np.int64(s)))
    return dist


def optimal_costs(mdp: MDP) -> np.ndarray:
    """Minimum cost from every state to a terminal state (every target visited): float64 (S,),
    inf where none is reachable. ``optimal_costs(mdp)[s0]`` equals ``optimal_actions(mdp, s0)[1]``."""
    return _optimal_costs(mdp.next_state, mdp.collision, mdp.terminal, action_costs(mdp))


@numba.njit(cache=True)
def _walk_costs(next_state, collision, terminal, cost_to_go, s0, cost, actions):
    """Follow ``cost_to_go`` from ``s0`` to a terminal state; returns the number of steps and
    writes the actions into ``actions`` when it is long enough (a first call with an empty array
    counts them). ValueError when a step does not lower the cost-to-go by its cost."""
    n, n_actions = next_state.shape
    per_state = 1 if cost.shape[0] > 1 else 0
    steps = 0
    s = s0
    while not terminal[s]:
        best, best_a = np.inf, -1
        for a in range(n_actions):
            if collision[s, a]:
                continue
            d = cost[s * per_state, a] + cost_to_go[next_state[s, a]]
            if d < best:
                best, best_a = d, a
        if best_a < 0 or not best <= cost_to_go[s] * (1.0 + 1e-12) or steps > n:
            raise ValueError("optimal_actions_from_costs: the cost-to-go is not this MDP's")
        if steps < actions.shape[0]:
            actions[steps] = best_a
        s = next_state[s, best_a]
        steps += 1
    return steps


@numba.njit(cache=True)
def _follow_costs(next_state, collision, terminal, cost_to_go, s0, cost):
    """The actions from ``s0`` along ``cost_to_go`` (`_optimal_costs`): in each state the
    non-colliding action whose cost plus its next state's cost-to-go is least (the first such
    action on a tie), until a terminal state. Every step lowers the cost-to-go by the step's cost
    (it is the minimum of exactly these sums), so the walk ends, and its cost is ``cost_to_go[s0]``.
    Empty when ``s0`` reaches no terminal state; ValueError when ``s0`` lies outside the tables."""
    n = next_state.shape[0]
    if not 0 <= s0 < n:
        raise ValueError("optimal_actions_from_costs: start state outside the MDP's tables")
    if not np.isfinite(cost_to_go[s0]):
        return np.empty(0, dtype=np.int8)
    steps = _walk_costs(next_state, collision, terminal, cost_to_go, s0, cost, np.empty(0, dtype=np.int8))
    actions = np.empty(steps, dtype=np.int8)
    _walk_costs(next_state, collision, terminal, cost_to_go, s0, cost, actions)
    return actions


def optimal_actions_from_costs(mdp: MDP, cost_to_go: np.ndarray, s0: int) -> tuple[np.ndarray, float]:
    """`optimal_actions` from the one backward pass of `optimal_costs`: the minimum-cost actions
    from ``s0``, found by following the cost-to-go forward (a walk of the path's length, not a
    Dijkstra search per start). The cost equals ``optimal_actions(mdp, s0)[1]``; on equal-cost
    paths the actions may differ from that search's.

    Returns:
        (actions int8 (n,), cost); cost is inf and actions empty when no path visits every target.
    """
    cost = action_costs(mdp)
    if cost_to_go.shape != (mdp.n_states,):
        raise ValueError(f"cost_to_go must have one value per state ({mdp.n_states}), got shape {cost_to_go.shape}")
    actions = _follow_costs(mdp.next_state, mdp.collision, mdp.terminal, cost_to_go, int(s0), cost)
    return actions, float(cost_to_go[int(s0)])


def value_iteration(mdp: MDP, gamma: float = 0.99, tol: float = 1e-9, max_iterations: int = 100_000) -> np.ndarray:
    """Optimal Q-function of ``mdp`` with discount ``gamma``: float64 (S, 3).

    Terminal states have value 0. Iterates the Bellman optimality operator until the largest
    change is below ``tol``.

    Raises:
        RuntimeError: no convergence within ``max_iterations``.
    """
    live = ~mdp.terminal[mdp.next_state]
    v = np.zeros(mdp.n_states)
    for _ in range(max_iterations):
        q = mdp.reward + gamma * np.where(live, v[mdp.next_state], 0.0)
        v_new = q.max(axis=1)
        v_new[mdp.terminal] = 0.0
        if np.max(np.abs(v_new - v)) < tol:
            q[mdp.terminal] = 0.0
            return q
        v = v_new
    raise RuntimeError(f"value iteration did not converge to {tol} in {max_iterations} iterations")


# ----------------------------------------------------------------------------------------------
