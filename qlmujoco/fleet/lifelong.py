"""The library's book streams served by a lifelong MAPF planner of `qlmujoco.mapf` (PIBT, LaCAM).

The warehouse study's lifelong planners (`qlmujoco.mapf.pibt.PIBTPlanner`,
`qlmujoco.mapf.lacam.LaCAMPlanner`) step every robot at once towards its current goal. Here they
serve the same task streams as the learned fleet and `centralized`'s planners, under the same
queue rule (`tasks.QUEUE_RULE`, applied by the same `kernels` functions) and the same movement
rule (chapter 3's ``follow="lower"``: a robot may enter a node in the step it is vacated only
behind a lower-indexed robot), and the trajectory is scored by `executor.run_from_positions`.

Per step: each active robot's goal is its book's bay (TO_BAY), its delivery point (CARRY) or the
nearest bay (RETURN, where it leaves the floor); the planner's ``step`` gives the next nodes. A
robot that finishes leaves the floor, and the planner is reset for the robots still on it (the
calling convention has a fixed fleet), with the seed of that reset; robots keep their index
order, so "lower index" stays the executor's. A planner that raises `PlanningTimeout` makes
every robot wait that step (counted). The loop stops at ``max_steps``.

The learned floor-state planners (`FLOOR_STATE`: `qlmujoco.warehouse.ql_shared`'s shared table
whose state grows with the floor, `qlmujoco.warehouse.ql_fleet`'s with the neighbour part learned
by a stage 4; docs/warehouse_learned.md) run here as well, their tables trained on `library_graph`
once per training seed (``train_seed``, through those modules' caches under ``results/``): a
reset keeps the table and seeds only their back-off. Their decisions are in index order, so they
follow only a lower index by construction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..mapf.graph import Graph, PlanningTimeout, graph_from_adjacency
from . import kernels
from .bound import books_and_starts
from .executor import FleetRun, run_from_positions
from .layout import Library
from .rules import MAX_FLEET_STEPS
from .tasks import CARRY, RETURN, TO_BAY, Books, Task, node_kinds

FLOOR_STATE = ("ql_shared", "ql_shared_escape", "ql_fleet", "ql_fleet_escape")
"""The learned floor-state planners (module docstring; names as in the warehouse study)."""
LIFELONG = ("pibt", "lacam") + FLOOR_STATE
"""The lifelong planners `run_lifelong` drives (names as in the warehouse study)."""
STEP_TIME_LIMIT_S = 0.1
"""Each planner step's time limit, s: LaCAM searches until then (its 80 %) and falls back to PIBT's step; a
wall-clock limit, so LaCAM's outcome can depend on the load (its fallbacks are counted)."""


def library_graph(library: Library) -> Graph:
    """The library's move graph (channel rides included) as a non-grid `qlmujoco.mapf.graph.Graph`."""
    return graph_from_adjacency(library.next_node[:, :4])


def make_planner(name: str, train_seed: int = 0):
    """A fresh lifelong planner ``name`` of `LIFELONG` with chapter 3's follow rule; a learned one
    (`FLOOR_STATE`) takes the table of training seed ``train_seed``."""
    if name in FLOOR_STATE:
        from ..warehouse import ql_fleet, ql_shared

        kinds = (ql_shared.QLSharedPlanner, ql_shared.QLSharedEscapePlanner, ql_fleet.QLFleetPlanner,
                 ql_fleet.QLFleetEscapePlanner)
        return dict(zip(FLOOR_STATE, kinds))[name](follow="lower", train_seed=train_seed)
    if name == "pibt":
        from ..mapf.pibt import PIBTPlanner

        return PIBTPlanner(follow="lower")
    if name == "lacam":
        from ..mapf.lacam import LaCAMPlanner

        return LaCAMPlanner(follow="lower")
    raise ValueError(f"planner must be one of {LIFELONG}, got {name!r}")


@dataclass(frozen=True)
class LifelongStats:
    """How one `run_lifelong` run went: planner steps, steps in which it raised `PlanningTimeout`
    (every robot waited), LaCAM's steps that fell back to PIBT's, resets (a robot left), the
    learned planners' back-off moves (``escapes``), seconds."""

    steps: int = 0
    timeouts: int = 0
    fallbacks: int = 0
    resets: int = 0
    escapes: int = 0
    seconds: float = 0.0


def table_record(library: Library, name: str, train_seed: int) -> dict:
    """What the table of learned planner ``name`` (`FLOOR_STATE`) of ``train_seed`` on the library
    is: the seed stored with it (``training_seed``), its layout digest, bytes, states and training
    (seconds, episodes), trained and cached when absent."""
    plan = make_planner(name, train_seed)
    plan.reset(library_graph(library), "grid4", 1, 0)
    rec = plan.training_record()
    return {"training_seed": int(plan.table.meta["seed"]), "table_digest": rec["digest"],
            **{k: rec[k] for k in ("table_bytes", "n_states", "n_stored_states", "training_seconds",
                                   "training_episodes")}}


def _goals(library: Library, pos, stage, p, d, robots) -> np.ndarray:
    """The current goal node of each robot of ``robots`` (its stage's goal; the nearest bay,
    lower bay index on a tie, while returning)."""
    out = np.empty(len(robots), dtype=np.int64)
    for k, i in enumerate(robots):
        if stage[i] == TO_BAY:
            out[k] = library.bay_nodes[p[i]]
        elif stage[i] == CARRY:
            out[k] = library.delivery_nodes[d[i]]
        elif stage[i] == RETURN:
            out[k] = library.bay_nodes[int(np.argmin(library.dist[pos[i], library.bay_nodes]))]
        else:
            raise AssertionError(f"robot {i} is done")
    return out


def run_lifelong(library: Library, books: Books | Task, n_robots: int, planner: str, *, seed: int = 0,
                 max_steps: int = MAX_FLEET_STEPS, starts=None, handover: str = "ours",
                 time_limit_s: float = STEP_TIME_LIMIT_S, train_seed: int = 0) -> tuple[FleetRun, LifelongStats]:
    """Serve a book stream with lifelong planner ``planner`` (module doc).

    Args:
        books: the book stream, or a `tasks.Task` (books and start nodes).
        n_robots: fleet size; must equal the number of start nodes.
        planner: one of `LIFELONG`.
        seed: the planner's seed (its reset after the k-th robot left takes ``seed + k``).
        time_limit_s: each step's time limit (a wall-clock limit: LaCAM's fallback count can
            depend on the machine's load).
        train_seed: the training seed of a learned planner's table (`FLOOR_STATE`; the same
            table for every reset).

    Returns:
        The run (`executor.FleetRun`, checked by `executor.run_from_positions` with the index
        follow rule) and its `LifelongStats`.
    """
    books, starts = books_and_starts(library, books, starts)
    if starts is None or len(starts) != n_robots:
        raise ValueError(f"give {n_robots} start nodes (a Task, or starts=)")
    graph = library_graph(library)
    kind = node_kinds(library, handover)
    t_begin = time.perf_counter()
    pos = np.array(starts, dtype=np.int64)
    p, d, stage, active, qptr = kernels.queue_state(n_robots)
    bb, bd = books.bay.copy(), books.delivery.copy()
    kernels.start_robots(pos, p, d, stage, active, qptr, bb, bd, library.bay_nodes, library.delivery_nodes, kind)
    counts = dict(steps=0, timeouts=0, fallbacks=0, resets=0, escapes=0)
    robots = [int(i) for i in np.flatnonzero(active)]
    plan = make_planner(planner, train_seed)
    plan.reset(graph, "grid4", max(1, len(robots)), seed)
    positions = [pos.copy()]
    t = 0
    while active.any() and t < max_steps:
        goals = _goals(library, pos, stage, p, d, robots)
        counts["steps"] += 1
        try:
            nxt, _ = plan.step(pos[robots].astype(np.int32), None, goals.astype(np.int32), time_limit_s)
            if getattr(plan, "last_status", "") == "fallback":
                counts["fallbacks"] += 1
        except PlanningTimeout:
            counts["timeouts"] += 1
            nxt = pos[robots]
        pos[robots] = np.asarray(nxt, dtype=np.int64)
        t += 1
        positions.append(pos.copy())
        left = False
        for i in robots:
            event = kernels.apply_event(i, pos, stage, p, d, active, qptr, bb, bd, library.bay_nodes,
                                        library.delivery_nodes, kind)
            left |= event == kernels.FINISH
        if left and active.any():
            robots = [int(i) for i in np.flatnonzero(active)]
            counts["resets"] += 1
            counts["escapes"] += getattr(plan, "escapes", 0)
            plan.reset(graph, "grid4", len(robots), seed + counts["resets"])  # a reset starts afresh
    counts["escapes"] += getattr(plan, "escapes", 0)
    failure = "" if not active.any() else f"step cap: not finished within {max_steps} steps"
    run = run_from_positions(library, books, np.array(positions), max_steps=max_steps, failure=failure,
                             handover=handover, follow="index")
    return run, LifelongStats(**counts, seconds=time.perf_counter() - t_begin)
