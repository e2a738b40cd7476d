"""Chapter 3's own table (eq. 3.1) as a lifelong planner on the ``library`` problem: the yardstick of
`qlmujoco.warehouse.ql_shared`'s encoding on the library itself (issue 22, item 1).

The table is `qlmujoco.fleet.train.train_curriculum`'s (stages 1 to 4 with the arrival check, the
chapter 3 study's default; cached as ``results/ql_eq31/seed_NN.npz`` with `qlmujoco.fleet.table`,
which refuses a table of another library). A lifelong planner sees goals, not tasks, so each
robot's eq. 3.1 state is rebuilt from its goal: a goal on a service bay is stage TO_BAY with that
bay (p) and delivery point 0 (the pick-up stage is trained with a fixed delivery point and
transferred to all, section 3.3.2: d does not steer it); a goal on a delivery point is stage CARRY
with that point (d) and the bay of the robot's previous goal (p); any other goal (an idle robot on
its own node) waits. Decisions in index order with eq. 3.1's neighbour bits from the robots before
it on their new nodes and the others on their old ones; a move onto a robot is masked (in chapter
3 it is a collision, a failed run; here it would fail the validator), as `ql_shared` does.
"""

from __future__ import annotations

from pathlib import Path as FilePath

import numba
import numpy as np

from ..fleet import kernels
from ..fleet.codes import CARRY, N_ACTIONS, TO_BAY, WAIT

TABLE_DIR = FilePath("results") / "ql_eq31"


def cached_fleet_table(seed: int, folder: FilePath = TABLE_DIR):
    """(library, q, training seconds, episodes) of the chapter 3 table of ``seed``, trained when absent."""
    import json

    from ..fleet.layout import load_library
    from ..fleet.table import load_fleet_q, save_fleet_table
    from ..fleet.train import train_curriculum

    lib = load_library("library_2floor")
    path = FilePath(folder) / f"seed_{seed:02d}.npz"
    if not path.exists():
        result = train_curriculum(lib, seed=seed)
        save_fleet_table(result, path)
        side = path.with_suffix(".json")
        side.write_text(json.dumps({"training_seconds": result.total_seconds, "training_episodes": result.episodes}))
    q, _ = load_fleet_q(path, lib)
    side = json.loads(path.with_suffix(".json").read_text()) if path.with_suffix(".json").exists() else {}
    return lib, q, side.get("training_seconds"), side.get("training_episodes")


@numba.njit(cache=True)
def eq31_step(q, next_node, n_bays, n_dp, pos, p, d, stage, use_bits, out):
    """One index-order step of the eq. 3.1 table (module docstring); ``stage`` < 0 waits; without
    ``use_bits`` every robot reads its bits-0 state (the moves onto robots still masked)."""
    n_nodes = next_node.shape[0]
    occ = np.full(n_nodes, -1, dtype=np.int64)
    for i in range(pos.shape[0]):
        occ[pos[i]] = i
    for i in range(pos.shape[0]):
        v = pos[i]
        out[i] = v
        if stage[i] < 0:
            continue
        bits = kernels.neighbour_bits(next_node, occ, v, i) if use_bits else 0
        s = kernels.encode(v, p[i], d[i], stage[i], bits, n_bays, n_dp)
        best = WAIT
        for a in range(N_ACTIONS - 1):
            u = next_node[v, a]
            if u >= 0 and occ[u] < 0 and q[s, a] > q[s, best]:
                best = a
        if best != WAIT:
            u = next_node[v, best]
            occ[v] = -1
            occ[u] = i
            out[i] = u


class Eq31Planner:
    """Eq. 3.1's table on the library problem (module docstring); grid4 only, library only."""

    name = "ql_eq31"
    use_bits = True

    def __init__(self, folder: FilePath = TABLE_DIR, **_):
        self.folder = FilePath(folder)

    def reset(self, graph, action_model, n_robots, seed) -> None:
        if action_model != "grid4":
            raise ValueError(f"{self.name} plans grid4 moves only, not {action_model!r}")
        self.lib, self.q, self.seconds, self.episodes = cached_fleet_table(seed, self.folder)
        if graph.n_nodes != self.lib.n_nodes:
            raise ValueError(f"{self.name}: serves the library's {self.lib.n_nodes} nodes only")
        self.next_node = np.asarray(self.lib.next_node, dtype=np.int64)
        self.bay_of = {int(b): i for i, b in enumerate(self.lib.bay_nodes)}
        self.dp_of = {int(x): i for i, x in enumerate(self.lib.delivery_nodes)}
        self.p = np.zeros(n_robots, dtype=np.int64)
        self.d = np.zeros(n_robots, dtype=np.int64)
        self.stage = np.zeros(n_robots, dtype=np.int64)
        self.out = np.zeros(n_robots, dtype=np.int64)

    def step(self, positions, headings, goals, time_limit_s: float = 1.0):
        for i, g in enumerate(np.asarray(goals).tolist()):
            if g == int(positions[i]):
                self.stage[i] = -1
            elif g in self.bay_of:
                self.stage[i], self.p[i], self.d[i] = TO_BAY, self.bay_of[g], 0
            elif g in self.dp_of:
                self.stage[i], self.d[i] = CARRY, self.dp_of[g]  # p: the bay of the previous goal
            else:
                self.stage[i] = -1
        eq31_step(self.q, self.next_node, len(self.lib.bays), len(self.lib.delivery),
                  np.asarray(positions, dtype=np.int64), self.p, self.d, self.stage, self.use_bits, self.out)
        return self.out.astype(np.int32), headings

    def training_record(self) -> dict:
        from ..fleet.rules import n_states

        n = n_states(self.lib)
        return {"training_seconds": self.seconds, "training_episodes": self.episodes, "n_states": n,
                "table_bytes": int(self.q.nbytes), "n_stored_states": n, "n_free": self.lib.n_nodes}


class Eq31Bits0Planner(Eq31Planner):
    """`Eq31Planner` reading only the bits-0 states of the same table, the moves onto robots masked:
    what ql_shared does with its own table. Between the two, only what stage 4 learned on the states
    with a robot around differs (the diagnostic of the library's loss, docs/warehouse_learned.md)."""

    name = "ql_eq31_bits0"
    use_bits = False
