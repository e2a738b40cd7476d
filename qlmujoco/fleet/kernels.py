"""The compiled rules of the fleet: one step of all robots, the queue rule, rewards, episodes.

Everything that decides what happens in the library lives here, once, and is used by the
trainer (`train`), the executor (`executor`), the replay of other methods' plans and the
PettingZoo environment (`env`); the rules are stated in `rules`.

Random numbers come from `qlmujoco.qlearning`'s seeded splitmix64 generator; the package-wide
kernel cache (`qlmujoco.kernel_cache`) recompiles these kernels whenever it changes.
"""

from __future__ import annotations

import numba
import numpy as np

from ..qlearning import _next_random
from .codes import BAY_NODE, CARRY, DONE, HANDOVER_NODE, N_ACTIONS, N_BITS, RETURN, TO_BAY, WAIT  # noqa: F401

NO_EVENT, PICKUP, DELIVERY, FINISH, HANDOVER = 0, 1, 2, 3, 4
OK, COLLISION, STEP_CAP = 0, 1, 2
R_STEP, R_WAIT, R_COLLISION, R_PICKUP, R_DELIVERY, R_FINISH, R_DISTANCE = range(7)
"""Indices of the reward-weight array (`rules.Rewards.as_array`)."""
LEARN_NONE, LEARN_ALL, LEARN_NEIGHBOURS = 0, 1, 2
"""`fleet_episode`'s ``learn``: no update; every state; only states with a robot around (bits > 0)."""
BOOTSTRAP_RETURN = 4
"""Added to ``learn``: a delivery bootstraps from the state the robot would have had returning
(its old book, stage RETURN), as the authors' code does, not from its next book's state."""


@numba.njit(cache=True, inline="always")
def encode(node, p, d, stage, bits, n_bays, n_dp):
    """Dense state index of eq. 3.1's (r, p, d, a, s_f, s_b, s_l, s_r)."""
    return (((node * n_bays + p) * n_dp + d) * 3 + stage) * N_BITS + bits


@numba.njit(cache=True)
def occupancy(pos, active, n_nodes):
    """int (n_nodes,): index of the active robot on each node, -1 where none."""
    occ = np.full(n_nodes, -1, dtype=np.int64)
    for i in range(pos.shape[0]):
        if active[i]:
            occ[pos[i]] = i
    return occ


@numba.njit(cache=True, inline="always")
def neighbour_bits(next_node, occ, node, me):
    """Bit ``a`` set when action ``a`` (up, down, left, right) leads onto another active robot."""
    bits = 0
    for a in range(4):
        m = next_node[node, a]
        if m >= 0 and occ[m] >= 0 and occ[m] != me:
            bits |= 1 << a
    return bits


@numba.njit(cache=True, inline="always")
def goal_distance(manhattan, bay_nodes, dp_nodes, node, stage, p, d):
    """D_M from ``node`` to the goal of ``stage``: the bay, the delivery point, the nearest bay."""
    if stage == TO_BAY:
        return manhattan[node, bay_nodes[p]]
    if stage == CARRY:
        return manhattan[node, dp_nodes[d]]
    best = np.inf
    for b in range(bay_nodes.shape[0]):
        best = min(best, manhattan[node, bay_nodes[b]])
    return best


@numba.njit(cache=True, inline="always")
def _take_book(i, p, d, stage, qptr, book_bay, book_dp):
    """Robot i takes the next book of the queue (stage TO_BAY) or, with none left, returns."""
    if qptr[0] < book_bay.shape[0]:
        p[i] = book_bay[qptr[0]]
        d[i] = book_dp[qptr[0]]
        qptr[0] += 1
        stage[i] = TO_BAY
    else:
        stage[i] = RETURN


@numba.njit(cache=True)
def apply_event(i, pos, stage, p, d, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind):
    """The queue rule (`tasks.QUEUE_RULE`) for robot ``i`` standing on ``pos[i]``; returns the event.

    ``kind`` is `tasks.node_kinds`: a delivery on a `HANDOVER_NODE` hands out the next book at
    once; elsewhere the robot returns, and takes the next book on the first `HANDOVER_NODE` it
    reaches while books are left (event HANDOVER), before it can finish on a bay."""
    node = pos[i]
    if stage[i] == TO_BAY and node == bay_nodes[p[i]]:
        stage[i] = CARRY
        return PICKUP
    if stage[i] == CARRY and node == dp_nodes[d[i]]:
        if kind[node] & HANDOVER_NODE:
            _take_book(i, p, d, stage, qptr, book_bay, book_dp)
        else:
            stage[i] = RETURN
        return DELIVERY
    if stage[i] == RETURN and kind[node] & HANDOVER_NODE and qptr[0] < book_bay.shape[0]:
        _take_book(i, p, d, stage, qptr, book_bay, book_dp)
        return HANDOVER
    if stage[i] == RETURN and kind[node] & BAY_NODE:
        stage[i] = DONE
        active[i] = False
        return FINISH
    return NO_EVENT


@numba.njit(cache=True)
def queue_state(n_robots):
    """The queue rule's state of ``n_robots`` robots before time 0: (p, d, stage, active, qptr),
    every robot active, with no book, and the queue at its first book (`start_robots` fills it)."""
    p = np.zeros(n_robots, dtype=np.int64)
    d = np.zeros(n_robots, dtype=np.int64)
    stage = np.zeros(n_robots, dtype=np.int64)
    active = np.ones(n_robots, dtype=np.bool_)
    qptr = np.zeros(1, dtype=np.int64)
    return p, d, stage, active, qptr


@numba.njit(cache=True)
def assign_books(n_robots, book_bay, book_dp, p, d, stage, qptr):
    """Time 0 of the queue rule: robot i takes book i while books last, else starts in RETURN."""
    for i in range(n_robots):
        p[i] = 0
        d[i] = 0
        _take_book(i, p, d, stage, qptr, book_bay, book_dp)


@numba.njit(cache=True)
def start_robots(pos, p, d, stage, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind):
    """Time 0: hand out the first books, then apply the events of the start nodes."""
    assign_books(pos.shape[0], book_bay, book_dp, p, d, stage, qptr)
    for i in range(pos.shape[0]):
        apply_event(i, pos, stage, p, d, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind)


@numba.njit(cache=True, inline="always")
def step_robot(i, action, next_node, pos, occ):
    """Robot ``i``'s (available) ``action`` on the floor: a move onto a node another robot stands
    on (``occ``, `occupancy`) is a collision and the robot stays; else it moves and ``occ`` follows.
    Returns whether it collided."""
    node = pos[i]
    target = next_node[node, action]
    collided = action != WAIT and occ[target] >= 0 and occ[target] != i
    if not collided:
        occ[node] = -1
        occ[target] = i
        pos[i] = target
    return collided


@numba.njit(cache=True)
def greedy_actions(q, next_node, n_bays, n_dp):
    """int8 (S,): the greedy action of every state, as `_best_available` chooses it (ties to
    waiting, then to the lower action index)."""
    out = np.empty(q.shape[0], dtype=np.int8)
    per_node = n_bays * n_dp * 3 * N_BITS
    for s in range(q.shape[0]):
        node = s // per_node
        best = WAIT
        for a in range(N_ACTIONS):
            if next_node[node, a] >= 0 and q[s, a] > q[s, best]:
                best = a
        out[s] = best
    return out


@numba.njit(cache=True)
def move_robot(i, action, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
               pos, p, d, stage, active, occ, qptr, book_bay, book_dp):
    """Robot ``i`` takes its (available) ``action`` now, the robots before it having moved.

    A move onto a node another robot stands on is a collision: the robot stays. Then the queue
    rule (`apply_event`) runs for it. ``occ`` (`occupancy`) is kept up to date; a robot that
    finishes keeps its node until the step ends.

    Returns:
        (reward of eq. 3.5, collided, event).
    """
    collided = step_robot(i, action, next_node, pos, occ)
    r = weights[R_STEP] - goal_distance(manhattan, bay_nodes, dp_nodes, pos[i], stage[i], p[i], d[i]) / (2.0 * weights[R_DISTANCE])
    if action == WAIT:
        r += weights[R_WAIT]
    if collided:
        r += weights[R_COLLISION]
    e = apply_event(i, pos, stage, p, d, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind)
    if e == PICKUP:
        r += weights[R_PICKUP]
    elif e == DELIVERY:
        r += weights[R_DELIVERY]
    elif e == FINISH:
        r += weights[R_FINISH]  # it leaves the floor; its node is free from the next step on
    return r, collided, e


@numba.njit(cache=True)
def fleet_step(next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
               pos, p, d, stage, active, actions, qptr, book_bay, book_dp, rewards, events):
    """One step of every active robot with actions chosen beforehand, applied in index order.

    Fills ``rewards`` (0 for inactive robots) and ``events``; returns bool (n,), who collided.
    """
    n = pos.shape[0]
    occ = occupancy(pos, active, next_node.shape[0])
    collided = np.zeros(n, dtype=np.bool_)
    for i in range(n):
        rewards[i] = 0.0
        events[i] = NO_EVENT
        if active[i]:
            rewards[i], collided[i], events[i] = move_robot(
                i, actions[i], next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                pos, p, d, stage, active, occ, qptr, book_bay, book_dp)
    return collided


@numba.njit(cache=True, inline="always")
def _best_available(q, s, available, node):
    best = WAIT
    for a in range(N_ACTIONS):
        if available[node, a] and q[s, a] > q[s, best]:
            best = a
    return best


@numba.njit(cache=True, inline="always")
def _choose(q, s, available, node, epsilon, rng):
    if epsilon > 0.0 and _next_random(rng) < epsilon:
        k = int(_next_random(rng) * available[node].sum())
        for a in range(N_ACTIONS):
            if available[node, a]:
                if k == 0:
                    return a
                k -= 1
    return _best_available(q, s, available, node)


@numba.njit(cache=True)
def fleet_episode(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                  pos, p, d, stage, active, qptr, book_bay, book_dp,
                  terminal_event, max_steps, epsilon, alpha, gamma, learn, fail_on_collision,
                  rng, visited, trace, steps, returns):
    """Run robots with the epsilon-greedy policy of the shared table ``q`` until all are done.

    Each step, robots decide and move one after the other in index order, each on its state
    (eq. 3.1) as the robots before it left the floor (`move_robot`). Robot state (``pos, p, d,
    stage, active``) and the queue pointer are updated in place. A robot whose event equals
    ``terminal_event`` (PICKUP, DELIVERY or FINISH) leaves the episode; FINISH is the whole task.
    With ``learn`` (`LEARN_ALL`) every robot updates ``q`` in index order after each step
    (Q-learning, max over the available actions of its state after the step; no bootstrap from a
    robot that left); `LEARN_NEIGHBOURS` updates only the states with a robot around, `LEARN_NONE`
    none; plus `BOOTSTRAP_RETURN`, a delivery bootstraps from the returning state.
    ``visited`` marks every
    state a robot acted from; ``trace`` (max_steps + 1, n) receives the nodes at each time when
    it has rows; ``steps[i]`` counts the steps robot i was active; ``returns[i]`` sums its rewards.

    Returns:
        (time steps taken, status OK / COLLISION / STEP_CAP, robot that collided or -1).
    """
    n = pos.shape[0]
    n_nodes, n_bays, n_dp = next_node.shape[0], bay_nodes.shape[0], dp_nodes.shape[0]
    available = next_node >= 0
    states = np.zeros(n, dtype=np.int64)
    actions = np.zeros(n, dtype=np.int64)
    rewards = np.zeros(n, dtype=np.float64)
    events = np.zeros(n, dtype=np.int64)
    old_book = np.zeros((n, 2), dtype=np.int64)
    was_active = np.zeros(n, dtype=np.bool_)
    mode, return_bootstrap = learn & 3, (learn & BOOTSTRAP_RETURN) != 0
    record = trace.shape[0] > 0
    if record:
        trace[0, :] = pos
    for t in range(max_steps):
        if not active.any():
            return t, OK, -1
        occ = occupancy(pos, active, n_nodes)
        for i in range(n):
            was_active[i] = active[i]
            if not active[i]:
                continue
            s = encode(pos[i], p[i], d[i], stage[i], neighbour_bits(next_node, occ, pos[i], i), n_bays, n_dp)
            states[i] = s
            visited[s] = True
            actions[i] = _choose(q, s, available, pos[i], epsilon, rng)
            old_book[i, 0], old_book[i, 1] = p[i], d[i]
            rewards[i], collided, event = move_robot(
                i, actions[i], next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                pos, p, d, stage, active, occ, qptr, book_bay, book_dp)
            events[i] = event
            steps[i] += 1
            returns[i] += rewards[i]
            if event == terminal_event and active[i]:
                active[i] = False
            if collided and fail_on_collision:
                if record:
                    trace[t + 1, :] = pos
                return t + 1, COLLISION, i
        if record:
            trace[t + 1, :] = pos
        if mode != LEARN_NONE:
            for i in range(n):
                if not was_active[i] or (mode == LEARN_NEIGHBOURS and states[i] % N_BITS == 0):
                    continue
                future = 0.0
                if active[i]:
                    bits = neighbour_bits(next_node, occ, pos[i], i)
                    if return_bootstrap and events[i] == DELIVERY:
                        s2 = encode(pos[i], old_book[i, 0], old_book[i, 1], RETURN, bits, n_bays, n_dp)
                    else:
                        s2 = encode(pos[i], p[i], d[i], stage[i], bits, n_bays, n_dp)
                    future = q[s2, _best_available(q, s2, available, pos[i])]
                s, a = states[i], actions[i]
                q[s, a] += alpha * (rewards[i] + gamma * future - q[s, a])
    if not active.any():
        return max_steps, OK, -1
    return max_steps, STEP_CAP, -1


@numba.njit(cache=True)
def run_episodes(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                 pool, n_robots, n_books, terminal_event, max_steps,
                 eps_max, eps_min, alpha, gamma, rng, visited, returns, learn):
    """Training episodes; one per entry of ``returns`` (filled with the mean return per robot).

    Single-robot episodes (``n_robots == 1`` and ``n_books == 0``) start from a uniformly drawn
    row ``(node, p, d, stage)`` of ``pool``. Otherwise every episode draws ``n_books`` books
    (uniform bay and delivery point) and distinct uniform start nodes, and the queue rule hands
    out the books. Epsilon follows eq. 3.6 from ``eps_max`` to ``eps_min`` over the episodes;
    ``learn`` as in `fleet_episode`.
    """
    n_nodes = next_node.shape[0]
    episodes = returns.shape[0]
    empty_trace = np.zeros((0, n_robots), dtype=np.int64)
    for e in range(episodes):
        epsilon = eps_max + (eps_min - eps_max) / episodes * e
        pos = np.zeros(n_robots, dtype=np.int64)
        p, d, stage, active, qptr = queue_state(n_robots)
        book_bay = np.zeros(n_books, dtype=np.int64)
        book_dp = np.zeros(n_books, dtype=np.int64)
        if n_books == 0:
            row = pool[int(_next_random(rng) * pool.shape[0])]
            pos[0], p[0], d[0], stage[0] = row[0], row[1], row[2], row[3]
        else:
            for b in range(n_books):
                book_bay[b] = int(_next_random(rng) * bay_nodes.shape[0])
                book_dp[b] = int(_next_random(rng) * dp_nodes.shape[0])
            for i in range(n_robots):
                while True:
                    cand = int(_next_random(rng) * n_nodes)
                    clash = False
                    for j in range(i):
                        if pos[j] == cand:
                            clash = True
                    if not clash:
                        pos[i] = cand
                        break
            start_robots(pos, p, d, stage, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind)
        steps = np.zeros(n_robots, dtype=np.int64)
        ret = np.zeros(n_robots, dtype=np.float64)
        fleet_episode(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                      pos, p, d, stage, active, qptr, book_bay, book_dp,
                      terminal_event, max_steps, epsilon, alpha, gamma, learn, False,
                      rng, visited, empty_trace, steps, ret)
        returns[e] = ret.mean()


@numba.njit(cache=True)
def replay(next_node, bay_nodes, dp_nodes, kind, positions, book_bay, book_dp, index_order):
    """Apply the queue rule to a given trajectory and check it is a valid fleet motion.

    Args:
        positions: int (T + 1, n), node of every robot at every time (a DONE robot's last node).
        index_order: a robot may enter a node another active robot left in the same step only if
            that robot has the lower index (`rules` RULES 3); False: in any order.

    Returns:
        (stage (T+1, n), goal node (T+1, n; -1 while returning or done), steps (n,),
        delivered, first bad time or -1, code: 0 valid, 1 not a move along an edge,
        2 two active robots on one node, 3 two robots swapped, 4 a done robot moved,
        5 a robot entered the node a higher-indexed robot left in the same step).
    """
    t_end, n = positions.shape[0], positions.shape[1]
    stage_tr = np.zeros((t_end, n), dtype=np.int64)
    goal_tr = np.full((t_end, n), -1, dtype=np.int64)
    steps = np.zeros(n, dtype=np.int64)
    p, d, stage, active, qptr = queue_state(n)
    delivered = 0
    bad_t, code = -1, 0
    for t in range(t_end):
        pos = positions[t].copy()
        if t > 0:
            for i in range(n):
                prev = positions[t - 1, i]
                if not active[i]:
                    if pos[i] != prev and bad_t < 0:
                        bad_t, code = t, 4
                    continue
                steps[i] += 1
                ok = False
                for a in range(N_ACTIONS):
                    if next_node[prev, a] == pos[i]:
                        ok = True
                if not ok and bad_t < 0:
                    bad_t, code = t, 1
                for j in range(n):
                    if j != i and active[j] and positions[t - 1, j] == pos[i] and pos[j] == prev and prev != pos[i] and bad_t < 0:
                        bad_t, code = t, 3
                    if (index_order and j > i and active[j] and positions[t - 1, j] == pos[i] and prev != pos[i]
                            and pos[j] != pos[i] and bad_t < 0):
                        bad_t, code = t, 5
        for i in range(n):
            for j in range(i + 1, n):
                if active[i] and active[j] and pos[i] == pos[j] and bad_t < 0:
                    bad_t, code = t, 2
        if t == 0:
            start_robots(pos, p, d, stage, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind)
        for i in range(n):
            if active[i] and t > 0:
                if apply_event(i, pos, stage, p, d, active, qptr, book_bay, book_dp, bay_nodes, dp_nodes, kind) == DELIVERY:
                    delivered += 1
        for i in range(n):
            stage_tr[t, i] = stage[i]
            if stage[i] == TO_BAY:
                goal_tr[t, i] = bay_nodes[p[i]]
            elif stage[i] == CARRY:
                goal_tr[t, i] = dp_nodes[d[i]]
    return stage_tr, goal_tr, steps, delivered, bad_t, code


@numba.njit(cache=True, inline="always")
def _row_hash(pos):
    """A 64-bit hash of a row of node ids (FNV-1a over the entries), to find repeated rows fast."""
    h = np.uint64(14695981039346656037)
    for v in pos:
        h = (h ^ np.uint64(v + 1)) * np.uint64(1099511628211)
    return h


@numba.njit(cache=True)
def _repeated(trace, hashes, since, t):
    """Whether row ``t`` of ``trace`` equals one of rows ``since .. t - 1``."""
    for k in range(since, t):
        if hashes[k] == hashes[t]:
            same = True
            for j in range(trace.shape[1]):
                if trace[k, j] != trace[t, j]:
                    same = False
                    break
            if same:
                return True
    return False


@numba.njit(cache=True, inline="always")
def _escape_action(next_node, occ, node, rng):
    """A uniform action among waiting and the moves onto nodes free now (`policy_episode`'s escape)."""
    count = 1
    for a in range(4):
        m = next_node[node, a]
        if m >= 0 and occ[m] < 0:
            count += 1
    k = int(_next_random(rng) * count)
    for a in range(4):
        m = next_node[node, a]
        if m >= 0 and occ[m] < 0:
            if k == 0:
                return a
            k -= 1
    return WAIT


@numba.njit(cache=True)
def policy_episode(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                   pos, p, d, stage, active, qptr, book_bay, book_dp, max_steps, escape, rng, visited, trace, steps):
    """A greedy evaluation run of the shared table (`fleet_episode` with epsilon 0, no learning,
    a collision failing the run) with the livelock detector and, with ``escape``, the rule that
    breaks livelocks.

    Detector: the joint state (every robot's node, stage, book and the queue) repeats with no
    event (pick-up, delivery, hand-over, finish) in between: the greedy fleet is deterministic,
    so from then on it would cycle for ever. Between events only the nodes change, so a repeated
    row of node ids since the last event is a repeated joint state.

    Escape rule (with ``escape`` > 0): in the step after a detection, every active robot, deciding
    in index order as always, takes with probability ``escape`` a uniform action among waiting
    and the moves onto nodes free at that moment instead of its greedy action (random
    symmetry breaking, as a randomised back-off). After each detection the detector's memory
    starts afresh (without the rule a cycle of period P is then found again every P steps).
    ``rng`` (splitmix64 state) is used only in escape steps, so without a livelock the run is the
    greedy run bit for bit. ``visited`` marks every state a robot acted from.

    Returns:
        (time steps taken, status OK / COLLISION / STEP_CAP, robot that collided or -1,
        livelocks detected, time of the first detection or -1).
    """
    n = pos.shape[0]
    n_nodes, n_bays, n_dp = next_node.shape[0], bay_nodes.shape[0], dp_nodes.shape[0]
    available = next_node >= 0
    hashes = np.zeros(max_steps + 1, dtype=np.uint64)
    trace[0, :] = pos
    hashes[0] = _row_hash(pos)
    since, detections, first, escaping = 0, 0, -1, False
    for t in range(max_steps):
        if not active.any():
            return t, OK, -1, detections, first
        occ = occupancy(pos, active, n_nodes)
        had_event = False
        for i in range(n):
            if not active[i]:
                continue
            s = encode(pos[i], p[i], d[i], stage[i], neighbour_bits(next_node, occ, pos[i], i), n_bays, n_dp)
            visited[s] = True
            if escaping and _next_random(rng) < escape:
                action = _escape_action(next_node, occ, pos[i], rng)
            else:
                action = _best_available(q, s, available, pos[i])
            _, collided, event = move_robot(i, action, next_node, manhattan, bay_nodes, dp_nodes, kind, weights,
                                            pos, p, d, stage, active, occ, qptr, book_bay, book_dp)
            steps[i] += 1
            if event != NO_EVENT:
                had_event = True
            if event == FINISH:
                active[i] = False
            if collided:
                trace[t + 1, :] = pos
                return t + 1, COLLISION, i, detections, first
        trace[t + 1, :] = pos
        hashes[t + 1] = _row_hash(pos)
        escaping = False
        if had_event:
            since = t + 1
        elif _repeated(trace, hashes, since, t + 1):
            detections += 1
            if first < 0:
                first = t + 1
            escaping = escape > 0.0
            since = t + 1
    if not active.any():
        return max_steps, OK, -1, detections, first
    return max_steps, STEP_CAP, -1, detections, first
