"""The arrival check of the shared fleet table: does its greedy policy arrive?

(Called the "convergence certificate" before: it certifies neither that the table converged nor
that a fleet run ends. It checks that the greedy policy arrives from the listed single-robot
states and from head-on two-robot encounters; it does not see several robots oscillating
together, the failures that remain at 9 robots: `executor.find_livelock` counts those in every
evaluation run. The module keeps its name for its command, ``python -m qlmujoco.fleet.certificate``.)

The fleet's counterpart of chapter 2's convergence checks (Algorithm 2: greedy rollouts from
every start state, the ones that fail become the next episodes' forced starts). Two checks, both
deterministic (greedy policy, no exploration), both on the rules of `kernels`:

* **Single robot** (`single_robot_check`): from every state a robot can be in with nobody
  around, ``(node, p, d, stage)`` for every node, bay ``p``, delivery point ``d`` and task stage
  (TO_BAY, CARRY, RETURN; the goal node itself left out: 23,325 states in the library), the
  greedy rollout of the table with the neighbour bits at 0 must reach the stage's goal (its bay,
  its delivery point, any bay). A robot of the fleet can be pushed anywhere by giving way, so
  every node counts, not only the nodes a lone robot passes. The rollout of a deterministic
  policy on one stage visits at most ``n_nodes`` distinct nodes, so one that has not arrived
  after ``n_nodes`` moves never does (it waits forever or cycles): the check is exact, not a
  step cap. With no state left, every leg of a lone robot's book stream ends (each starts from
  a checked state), so it fails only if its legs together pass the step cap.
* **Two-robot encounters** (`encounter_check`): two robots meeting head-on across every move of
  the library. For each edge ``{u, v}`` of the graph (channel rides included), the robot on
  ``u`` takes every task for which ``v`` is nearer its goal than ``u`` (TO_BAY to a bay, CARRY
  to a delivery point, RETURN to the nearest bay) with every value of the index the task leaves
  free (a TO_BAY robot's delivery point, a CARRY robot's bay, both for RETURN), the robot on
  ``v`` every task for which ``u`` is nearer, and each pair comes in both index orders (the lower
  index decides first, `rules` RULES 3): 1,730,600 encounters in the library (`encounters`).
  Each robot's leg ends at its goal, where it leaves the floor. An encounter passes when both
  legs end without a collision, by the rules of `kernels` (`kernels.step_robot`,
  `kernels.apply_event`); the two robots' greedy dynamics are deterministic in their two nodes,
  so a repeated pair of nodes is a cycle that never ends, and the check is exact too.

`train.train_curriculum` runs both checks after every stage and trains from the failing states
(forced starts) until none is left or the budget runs out (`train` RULES 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from . import kernels
from .layout import Library
from .tasks import BAY_NODE, CARRY, N_TASK_STAGES, RETURN, STAGE_NAMES, TO_BAY, node_kinds

NO_ARRIVAL = -1


# ----------------------------------------------------------------------------------------------
# Compiled rollouts


@numba.njit(cache=True, inline="always")
def _at_goal(node, stage, p, d, bay_nodes, dp_nodes, kind):
    if stage == TO_BAY:
        return node == bay_nodes[p]
    if stage == CARRY:
        return node == dp_nodes[d]
    return (kind[node] & BAY_NODE) != 0


@numba.njit(cache=True)
def greedy_steps(greedy, next_node, bay_nodes, dp_nodes, kind, rows):
    """Moves the greedy single-robot policy (``greedy``, `kernels.greedy_actions`; neighbour bits
    0) needs from each row ``(node, p, d, stage)`` to the stage's goal, `NO_ARRIVAL` (-1) when it
    never gets there."""
    n_nodes, n_bays, n_dp = next_node.shape[0], bay_nodes.shape[0], dp_nodes.shape[0]
    out = np.empty(rows.shape[0], dtype=np.int64)
    for k in range(rows.shape[0]):
        node, p, d, stage = rows[k, 0], rows[k, 1], rows[k, 2], rows[k, 3]
        n = 0
        while not _at_goal(node, stage, p, d, bay_nodes, dp_nodes, kind) and n < n_nodes:
            node = next_node[node, greedy[kernels.encode(node, p, d, stage, 0, n_bays, n_dp)]]
            n += 1
        out[k] = n if _at_goal(node, stage, p, d, bay_nodes, dp_nodes, kind) else NO_ARRIVAL
    return out


@numba.njit(cache=True)
def _place(row, pos, p, d, stage):
    for i in range(2):
        pos[i], p[i], d[i], stage[i] = row[4 * i], row[4 * i + 1], row[4 * i + 2], row[4 * i + 3]


@numba.njit(cache=True)
def _encounter_steps(greedy, next_node, bay_nodes, dp_nodes, kind, row, occ, seen, keys):
    """Time steps until both robots of encounter ``row`` reached the goal of their current leg
    (each leaves the floor there), `NO_ARRIVAL` on a collision or when the pair can never get
    there: the greedy dynamics of two robots are deterministic in their nodes, so a repeated pair
    of nodes is a cycle. ``greedy``: `kernels.greedy_actions`; the rules of `kernels` (decisions
    in index order, `kernels.step_robot`, `kernels.apply_event`).

    Scratch space, as `encounter_outcomes` makes it and left so on return: ``occ`` (n_nodes,)
    all -1, ``seen`` ((n_nodes + 1) ** 2,) all False, ``keys`` as long.
    """
    n_nodes, n_bays, n_dp = next_node.shape[0], bay_nodes.shape[0], dp_nodes.shape[0]
    no_books = keys[:0]
    pos = np.empty(2, dtype=np.int64)
    p, d, stage, active, qptr = kernels.queue_state(2)
    _place(row, pos, p, d, stage)
    occ[pos[0]], occ[pos[1]] = 0, 1
    t = 0
    result = NO_ARRIVAL
    collided = False
    while not collided:
        if not (active[0] or active[1]):
            result = t
            break
        key = (pos[0] if active[0] else n_nodes) * (n_nodes + 1) + (pos[1] if active[1] else n_nodes)
        if seen[key]:
            break
        seen[key] = True
        keys[t] = key
        t += 1
        for i in range(2):
            if not active[i]:
                continue
            bits = kernels.neighbour_bits(next_node, occ, pos[i], i)
            a = greedy[kernels.encode(pos[i], p[i], d[i], stage[i], bits, n_bays, n_dp)]
            collided = kernels.step_robot(i, a, next_node, pos, occ)
            if collided:
                break
            if kernels.apply_event(i, pos, stage, p, d, active, qptr, no_books, no_books, bay_nodes, dp_nodes,
                                   kind) != kernels.NO_EVENT:
                active[i] = False
        for i in range(2):  # a robot that reached its goal leaves the floor at the end of the step
            if not active[i] and occ[pos[i]] == i:
                occ[pos[i]] = -1
    for i in range(2):
        if occ[pos[i]] == i:
            occ[pos[i]] = -1
    for k in range(t):
        seen[keys[k]] = False
    return result


@numba.njit(cache=True)
def encounter_outcomes(greedy, next_node, bay_nodes, dp_nodes, kind, rows):
    """`_encounter_steps` of each row ``(node, p, d, stage) x 2``; int (K,)."""
    out = np.empty(rows.shape[0], dtype=np.int64)
    occ = np.full(next_node.shape[0], -1, dtype=np.int64)
    seen = np.zeros((next_node.shape[0] + 1) ** 2, dtype=np.bool_)
    keys = np.zeros(seen.shape[0], dtype=np.int64)
    for k in range(rows.shape[0]):
        out[k] = _encounter_steps(greedy, next_node, bay_nodes, dp_nodes, kind, rows[k], occ, seen, keys)
    return out


@numba.njit(cache=True)
def encounter_episodes(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights, rows, cap,
                       eps_max, eps_min, alpha, gamma, learn, rng, visited, returns):
    """Training episodes from encounter rows drawn uniformly (forced starts), one per entry of
    ``returns`` (the mean return per robot); epsilon by eq. 3.6 from ``eps_max`` to ``eps_min``;
    ``learn`` as in `kernels.fleet_episode`. Each robot finishes its book and returns (empty
    queue), at most ``cap`` steps."""
    episodes = returns.shape[0]
    no_books = np.zeros(0, dtype=np.int64)
    empty_trace = np.zeros((0, 2), dtype=np.int64)
    for e in range(episodes):
        epsilon = eps_max + (eps_min - eps_max) / episodes * e
        pos = np.zeros(2, dtype=np.int64)
        p, d, stage, active, qptr = kernels.queue_state(2)
        _place(rows[int(kernels._next_random(rng) * rows.shape[0])], pos, p, d, stage)
        steps = np.zeros(2, dtype=np.int64)
        ret = np.zeros(2)
        kernels.fleet_episode(q, next_node, manhattan, bay_nodes, dp_nodes, kind, weights, pos, p, d, stage,
                              active, qptr, no_books, no_books, kernels.FINISH, cap, epsilon, alpha, gamma,
                              learn, False, rng, visited, empty_trace, steps, ret)
        returns[e] = ret.mean()


# ----------------------------------------------------------------------------------------------
# The state sets


def single_robot_rows(library: Library, stages=(TO_BAY, CARRY, RETURN)) -> np.ndarray:
    """int (K, 4): every ``(node, p, d, stage)`` of the given task stages whose node is not
    already the stage's goal, in (stage, node, p, d) order."""
    nb, nd = len(library.bays), len(library.delivery)
    is_bay = np.zeros(library.n_nodes, dtype=bool)
    is_bay[library.bay_nodes] = True
    out = []
    for stage in stages:
        n_, p_, d_ = (a.reshape(-1) for a in np.meshgrid(np.arange(library.n_nodes), np.arange(nb), np.arange(nd),
                                                         indexing="ij"))
        if stage == TO_BAY:
            keep = n_ != library.bay_nodes[p_]
        elif stage == CARRY:
            keep = n_ != library.delivery_nodes[d_]
        else:
            keep = ~is_bay[n_]
        out.append(np.stack([n_[keep], p_[keep], d_[keep], np.full(keep.sum(), stage)], axis=1))
    return np.concatenate(out).astype(np.int64) if out else np.zeros((0, 4), dtype=np.int64)


def _task_distances(library: Library) -> list[tuple[int, int, np.ndarray]]:
    """(stage, goal index, distance of every node to the goal) of each encounter task: TO_BAY to
    each bay, CARRY to each delivery point, RETURN to the nearest bay."""
    dist = library.dist
    out = [(TO_BAY, b, dist[:, n]) for b, n in enumerate(library.bay_nodes)]
    out += [(CARRY, i, dist[:, n]) for i, n in enumerate(library.delivery_nodes)]
    out.append((RETURN, 0, dist[:, library.bay_nodes].min(axis=1)))
    return out


def _robot_states(library: Library, node: int, tasks) -> np.ndarray:
    """int (K, 4): ``(node, p, d, stage)`` for each task, with every value of the index the task
    does not fix (a TO_BAY robot's delivery point, a CARRY robot's bay, both for RETURN)."""
    nb, nd = len(library.bays), len(library.delivery)
    rows = []
    for stage, goal, _ in tasks:
        if stage == TO_BAY:
            p, d = np.full(nd, goal), np.arange(nd)
        elif stage == CARRY:
            p, d = np.arange(nb), np.full(nb, goal)
        else:
            p, d = np.repeat(np.arange(nb), nd), np.tile(np.arange(nd), nb)
        rows.append(np.stack([np.full(p.size, node), p, d, np.full(p.size, stage)], axis=1))
    return np.concatenate(rows) if rows else np.zeros((0, 4), dtype=np.int64)


_ENCOUNTERS: dict[str, np.ndarray] = {}


def encounters(library: Library, sample: int | None = None) -> np.ndarray:
    """int16 (K, 8): the head-on encounters of the module doc, rows ``(node, p, d, stage)`` of the
    robot with index 0, then of the robot with index 1; with ``sample``, a sample of that many of
    them drawn with seed 0 (the same on every machine), in the same order.

    For each edge ``{u, v}`` (u < v), the robot on ``u`` takes every task for which ``v`` is
    nearer its goal than ``u``, with every value of the index it leaves free, the robot on ``v``
    every task for which ``u`` is nearer, and each pair comes in both index orders."""
    key = library.content_hash
    if key not in _ENCOUNTERS:
        tasks = _task_distances(library)
        blocks = []
        for u in range(library.n_nodes):
            for v in library.neighbours(u):
                if v <= u:
                    continue
                a = _robot_states(library, u, [t for t in tasks if t[2][v] < t[2][u]])
                b = _robot_states(library, v, [t for t in tasks if t[2][u] < t[2][v]])
                if not (len(a) and len(b)):
                    continue
                ab = np.concatenate([np.repeat(a, len(b), axis=0), np.tile(b, (len(a), 1))], axis=1)
                blocks += [ab, np.concatenate([ab[:, 4:], ab[:, :4]], axis=1)]
        rows = np.concatenate(blocks).astype(np.int16) if blocks else np.zeros((0, 8), dtype=np.int16)
        rows.setflags(write=False)
        _ENCOUNTERS[key] = rows
    rows = _ENCOUNTERS[key]
    if sample is not None and sample < rows.shape[0]:
        pick = np.sort(np.random.default_rng(0).choice(rows.shape[0], size=sample, replace=False))
        rows = rows[pick]
    return rows


# ----------------------------------------------------------------------------------------------
# The checks


@dataclass(frozen=True, eq=False)
class SingleCheck:
    """`single_robot_check`'s result.

    Attributes:
        rows: int (K, 4), the states checked.
        steps: int (K,), moves to the goal, -1 where the policy never arrives.
        excess: int (K,), moves beyond the shortest path (0 where it never arrives).
    """

    rows: np.ndarray
    steps: np.ndarray
    excess: np.ndarray

    @property
    def failing(self) -> np.ndarray:
        """int (F, 4): the rows that never arrive."""
        return self.rows[self.steps == NO_ARRIVAL]

    def not_arriving(self) -> dict[str, int]:
        """Rows that never arrive, per task stage, and their ``total``."""
        fail = self.steps == NO_ARRIVAL
        out = {STAGE_NAMES[s]: int((fail & (self.rows[:, 3] == s)).sum()) for s in range(N_TASK_STAGES)
               if (self.rows[:, 3] == s).any()}
        out["total"] = int(fail.sum())
        return out

    def summary(self) -> dict:
        ok = self.steps != NO_ARRIVAL
        return {"states": int(self.rows.shape[0]), "not_arriving": self.not_arriving(),
                "mean_excess_moves": float(self.excess[ok].mean()) if ok.any() else float("nan"),
                "optimal_share": float((self.excess[ok] == 0).mean()) if ok.any() else float("nan")}


def _kind(library: Library) -> np.ndarray:
    return node_kinds(library, "ours")


def _greedy(library: Library, q: np.ndarray) -> np.ndarray:
    return kernels.greedy_actions(q, library.next_node, len(library.bays), len(library.delivery))


def goal_distance_moves(library: Library, rows: np.ndarray) -> np.ndarray:
    """int (K,): shortest-path moves from each row's node to its stage's goal."""
    node, p, d, stage = rows.T
    out = library.dist[node, library.bay_nodes[p]].copy()
    carry = stage == CARRY
    out[carry] = library.dist[node[carry], library.delivery_nodes[d[carry]]]
    ret = stage == RETURN
    out[ret] = library.dist[node[ret]][:, library.bay_nodes].min(axis=1)
    return out


def single_robot_check(library: Library, q: np.ndarray, rows: np.ndarray | None = None) -> SingleCheck:
    """The single-robot arrival check (module doc) of table ``q`` over ``rows`` (default: all)."""
    rows = single_robot_rows(library) if rows is None else np.ascontiguousarray(rows, dtype=np.int64)
    steps = greedy_steps(_greedy(library, q), library.next_node, library.bay_nodes, library.delivery_nodes,
                         _kind(library), rows)
    excess = np.where(steps == NO_ARRIVAL, 0, steps - goal_distance_moves(library, rows))
    return SingleCheck(rows, steps, excess)


@dataclass(frozen=True, eq=False)
class EncounterCheck:
    """`encounter_check`'s result: ``rows`` int (K, 8) and ``steps`` int (K,), -1 where the pair
    collided or was not back within the cap."""

    rows: np.ndarray
    steps: np.ndarray

    @property
    def failing(self) -> np.ndarray:
        return self.rows[self.steps == NO_ARRIVAL]

    def not_arriving(self) -> int:
        return int((self.steps == NO_ARRIVAL).sum())

    def summary(self) -> dict:
        return {"encounters": int(self.rows.shape[0]), "not_arriving": self.not_arriving()}


def encounter_check(library: Library, q: np.ndarray, rows: np.ndarray | None = None) -> EncounterCheck:
    """The two-robot arrival check (module doc) of table ``q`` over ``rows`` (default: all)."""
    rows = encounters(library) if rows is None else np.ascontiguousarray(rows)
    steps = encounter_outcomes(_greedy(library, q), library.next_node, library.bay_nodes, library.delivery_nodes,
                               _kind(library), rows)
    return EncounterCheck(rows, steps)


def main(argv: list[str] | None = None) -> int:
    """``python -m qlmujoco.fleet.certificate TABLE.npz ...``: the arrival check of saved tables.

    Every table is read before any check runs: a file that is not a saved table of this library
    (`table.load_fleet_q`) stops the command with one line naming it and what is wrong, exit 2."""
    import argparse

    from ..cli import refuse
    from .layout import load_library
    from .table import load_fleet_q

    parser = argparse.ArgumentParser(prog="python -m qlmujoco.fleet.certificate",
                                     description="The arrival check of saved fleet tables: count the single-robot "
                                                 "states and two-robot encounters whose greedy policy never arrives.")
    parser.add_argument("tables", nargs="+", help="tables saved by the study (tables/seed_NN.npz)")
    parser.add_argument("--library", default="library_2floor", help="library file or shipped name")
    args = parser.parse_args(argv)
    try:
        library = load_library(args.library)
    except ValueError as exc:  # MapError: missing, a folder, unreadable, malformed, over the memory budget
        refuse(f"--library: {exc}")
    tables = []
    for path in args.tables:
        try:
            tables.append((path, load_fleet_q(path, library)[0]))
        except ValueError as exc:
            refuse(str(exc))
    rows = encounters(library)
    print(f"{'table':40s} {'to bay':>7} {'carry':>7} {'return':>7} {'of':>7} {'encounters':>10} {'of':>10}")
    for path, q in tables:
        single = single_robot_check(library, q).not_arriving()
        pairs = encounter_check(library, q, rows).not_arriving()
        print(f"{path:40s} {single['to_bay']:7d} {single['carry']:7d} {single['return']:7d}"
              f" {len(single_robot_rows(library)):7,d} {pairs:10,d} {len(rows):10,d}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
