"""ql_shared with chapter 3's fleet stage: the neighbour part of the state stored and learned.

`qlmujoco.warehouse.ql_shared` stores only the bits-0 part of its state and masks the moves onto
robots (T8's argmax, unlearned). On the library that deadlocks where eq. 3.1's table, whose stage 4
learned the states with a robot around, does not (docs/warehouse_learned.md). This module adds that
stage to the same encoding:

1. the single-robot table of `ql_shared.cached_table` (curriculum, arrival check);
2. T8 (`qlmujoco.fleet.train.transfer_to_neighbours`): each of the 16 neighbour patterns gets 80 %
   of the bits-0 values and -100 for the moves onto a robot; table (n_stored x 16, 5), float32;
3. stage 4: lifelong episodes of ``robots`` robots (default one for 25 free cells: Table 5's 4
   robots on the library's 106 nodes), as many as a budget of 8 million robot-steps allows (20,000
   episodes of 100 steps on the library), on distinct seeded starts and goals
   (a robot that arrives gets a new goal), ``steps`` steps each, decisions in index order on the
   state as the robots before it left the floor, epsilon-greedy (``epsilon``), a move onto a robot
   a collision (-150, the robot stays), Q-learning only on the states with a robot around (chapter
   3's stage 4, `qlmujoco.fleet.kernels.LEARN_NEIGHBOURS`), bootstrapping from the state after
   every robot moved, an arrival terminal (+100).

The planner (`QLFleetPlanner`, method ``ql_fleet``; `ql_shared.fleet_step` with ``with_bits``)
reads the state with its bits and still masks the moves onto robots (a collision would fail the validator); with ``escape`` it adds the random
back-off of `ql_shared.fleet_step`. Grid4 only.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path as FilePath

import numba
import numpy as np

from ..fleet.kernels import neighbour_bits
from ..qlearning import _next_random
from . import ql_shared as Q

TABLE_DIR = FilePath("results") / "ql_fleet"
R_COLLISION = -150.0


FREE_CELLS_PER_ROBOT = 25
"""Stage 4's density, generated from the layout: one robot for 25 free cells (Table 5's largest
level, 4 robots, on the library's 106 nodes), at least 2."""


@dataclass(frozen=True)
class FleetConfig:
    """Stage 4's budget (module docstring); ``robots`` None: from the layout (`FREE_CELLS_PER_ROBOT`)."""

    robot_steps: int = 8_000_000
    robots: int | None = None
    steps: int = 100
    epsilon: float = 0.1

    def fleet_size(self, n_free: int) -> int:
        return self.robots if self.robots is not None else max(2, round(n_free / FREE_CELLS_PER_ROBOT))

    def episodes(self, n_free: int) -> int:
        """Episodes of the budget: ``robot_steps`` robot-steps (20,000 episodes of 4 robots on the library)."""
        return max(1, self.robot_steps // (self.fleet_size(n_free) * self.steps))

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@numba.njit(cache=True)
def _random_free(free_nodes, rng):
    return free_nodes[int(_next_random(rng) * free_nodes.shape[0])]


@numba.njit(cache=True)
def _draw_goal(i, pos, goal, dist, free_nodes, nbr, allowed, rng):
    """Robot i's next goal, a uniform free node other than its own, and its distance table."""
    g = _random_free(free_nodes, rng)
    while g == pos[i]:
        g = _random_free(free_nodes, rng)
    goal[i] = g
    target = np.zeros(nbr.shape[0], dtype=np.bool_)
    target[g] = True
    dist[i] = Q.domain_distances(nbr, allowed, target)


@numba.njit(cache=True)
def stage4(qf, nbr, offset, node_block, near, local, region_size, free_nodes, robots, steps, episodes,
           epsilon, alpha, gamma, n_cells, rng):
    """Stage 4 (module docstring) on ``qf`` (n_stored * 16, 5), each robot's distances by a BFS from
    its goal. Returns the updates made."""
    n = nbr.shape[0]
    pos = np.zeros(robots, dtype=np.int64)
    goal = np.zeros(robots, dtype=np.int64)
    dist = np.zeros((robots, n), dtype=np.int64)
    states = np.zeros(robots, dtype=np.int64)
    acts = np.zeros(robots, dtype=np.int64)
    rew = np.zeros(robots)
    arrived = np.zeros(robots, dtype=np.bool_)
    occ = np.full(n, -1, dtype=np.int64)
    allowed = np.ones(n, dtype=np.bool_)
    updates = 0
    for e in range(episodes):
        occ[:] = -1
        for i in range(robots):
            v = _random_free(free_nodes, rng)
            while occ[v] >= 0:
                v = _random_free(free_nodes, rng)
            pos[i] = v
            occ[v] = i
        for i in range(robots):
            _draw_goal(i, pos, goal, dist, free_nodes, nbr, allowed, rng)
        for _ in range(steps):
            for i in range(robots):
                v = pos[i]
                s = Q.state_of(offset, node_block, near, local, region_size, v, goal[i]) * Q.N_BITS + neighbour_bits(nbr, occ, v, i)
                states[i] = s
                if _next_random(rng) < epsilon:
                    act = Q.random_action(nbr, v, rng)
                else:
                    act = Q._greedy(qf, s, nbr, v)
                acts[i] = act
                r = Q.R_STEP + (Q.R_WAIT if act == Q.WAIT else 0.0)
                u = v if act == Q.WAIT else nbr[v, act]
                if u != v and occ[u] >= 0:
                    r += R_COLLISION
                    u = v
                if u != v:
                    occ[v] = -1
                    occ[u] = i
                    pos[i] = u
                arrived[i] = u == goal[i]
                rew[i] = r + (Q.R_ARRIVE if arrived[i] else -dist[i, u] / (2.0 * n_cells))
            for i in range(robots):
                s = states[i]
                if s % Q.N_BITS == 0:
                    continue
                future = 0.0
                if not arrived[i]:
                    v = pos[i]
                    s2 = Q.state_of(offset, node_block, near, local, region_size, v, goal[i]) * Q.N_BITS + neighbour_bits(nbr, occ, v, i)
                    future = qf[s2, Q._greedy(qf, s2, nbr, v)]
                qf[s, acts[i]] += alpha * (rew[i] + gamma * future - qf[s, acts[i]])
                updates += 1
            for i in range(robots):
                if arrived[i]:
                    _draw_goal(i, pos, goal, dist, free_nodes, nbr, allowed, rng)
    return updates


def expand_t8(q: np.ndarray, factor: float = 0.8, blocked: float = -100.0) -> np.ndarray:
    """T8 on the bits-0 table: (n_stored * 16, 5), pattern 0 the table itself (module docstring)."""
    out = np.repeat(q[:, None, :], Q.N_BITS, axis=1)
    for bits in range(1, Q.N_BITS):
        out[:, bits, :] *= factor
        for a in range(4):
            if bits >> a & 1:
                out[:, bits, a] = blocked
    return out.reshape(-1, Q.N_ACTIONS).astype(np.float32)


def train_fleet_table(graph, seed: int = 0, config: Q.QLConfig = Q.QLConfig(), fleet: FleetConfig = FleetConfig(),
                      folder: FilePath = Q.TABLE_DIR) -> Q.TrainedTable:
    """Steps 1 to 3 of the module docstring; the bits-0 table comes from (or goes to) ``folder``."""
    base = Q.cached_table(graph, seed, config, folder)
    t0 = time.perf_counter()
    e = base.encoding
    qf = expand_t8(base.q)
    rng = np.array([(int(seed) * 0x9E3779B97F4A7C15 + 7) % 2**64], dtype=np.uint64)
    n_free = int(graph.free.sum())
    updates = stage4(qf, np.asarray(graph.neighbors, dtype=np.int64), e.offset, e.node_block, e.near, e.local,
                     e.region_size, np.flatnonzero(graph.free).astype(np.int64), fleet.fleet_size(n_free), fleet.steps,
                     fleet.episodes(n_free), fleet.epsilon, config.alpha, config.gamma, float(graph.free.shape[0]), rng)
    seconds = time.perf_counter() - t0
    meta = dict(base.meta)
    meta.update(fleet=fleet.to_dict(), fleet_robots=fleet.fleet_size(n_free), fleet_episodes=fleet.episodes(n_free),
                fleet_seconds=seconds, fleet_updates=int(updates),
                training_seconds=base.meta["training_seconds"] + seconds,
                training_episodes=base.meta["training_episodes"] + fleet.episodes(n_free),
                table_bytes=int(qf.nbytes), n_stored_states=int(qf.shape[0]))
    return Q.TrainedTable(q=qf, encoding=e, meta=meta)


def cached_fleet_table(graph, seed: int, config: Q.QLConfig = Q.QLConfig(), fleet: FleetConfig = FleetConfig(),
                       folder: FilePath = TABLE_DIR) -> Q.TrainedTable:
    code = hashlib.sha256(FilePath(__file__).read_bytes() + FilePath(Q.__file__).read_bytes()).hexdigest()[:16]
    key = hashlib.sha256(json.dumps([Q.layout_digest(graph), seed, config.to_dict(), fleet.to_dict(), code],
                                    sort_keys=True).encode()).hexdigest()[:12]
    path = FilePath(folder) / f"{Q.layout_digest(graph)}_{key}.npz"
    if path.exists():
        meta = Q.read_meta(path)
        with np.load(path, allow_pickle=False) as z:
            return Q.TrainedTable(q=np.array(z["q"]), encoding=Q.build_encoding(graph, config.block_size), meta=meta)
    table = train_fleet_table(graph, seed, config, fleet)
    Q.save_table(table, path)
    return table


class QLFleetPlanner(Q.QLSharedPlanner):
    """ql_shared with the fleet stage (module docstring); ``escape`` as `ql_shared.QLSharedPlanner`."""

    name = "ql_fleet"
    with_bits = True

    def __init__(self, table=None, escape: float = 0.0, fleet: FleetConfig = FleetConfig(), **kwargs):
        super().__init__(None, escape=escape, **kwargs)
        self.fleet = fleet

    def _load(self, graph, seed: int) -> Q.TrainedTable:
        return cached_fleet_table(graph, seed, self.config, self.fleet)


class QLFleetEscapePlanner(QLFleetPlanner):
    """`QLFleetPlanner` with the random back-off (escape 0.5, patience 4)."""

    name = "ql_fleet_escape"

    def __init__(self, table=None, escape: float = 0.5, **kwargs):
        super().__init__(table, escape=escape, **kwargs)
