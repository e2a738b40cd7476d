"""Studies of many simulation runs: run keys, an append-only store, resume, and the Ray backend.

A run is a pure function of its `RunSpec`: (map, planner, reward weights, controller, start pose,
QL seed and schedule, model parameters) -> one record. `RunSpec.key` hashes those inputs together
with the map's content and a hash of the code a run depends on and of the robot model
(`CODE_HASH`), so a record on disk is reused only for exactly the run that made it.

`run_specs` plans the runs that are not yet on disk in this process (training each Q-table it
needs once), drives their paths on worker processes or a Ray cluster, and appends each record to a
JSON-lines store as it finishes. Identical paths (two planners agreeing from one start) are driven
once. Records come back in the order of the specs, whatever the number of workers or the order in
which they finished; simulation is deterministic, so they do not depend on either.

The store and the backends are `qlmujoco.store`'s: every record carries a digest of its content,
and a stored record that is incomplete, not JSON, lacks a field of `RECORD_FIELDS` or does not
match its digest is simulated again, with one line on stderr saying so.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
from contextlib import closing
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from .batch import SIM_FIELDS, check_controller, simulate_task
from .grid import GridMap, load_map
from .mdp import MDP, RewardWeights, build_mdp
from .metrics import path_metrics, turn_kinds
from .path import Path, Pose
from .scene import ROBOT_DIR
from .store import BACKENDS, backend_session, keep_only, load_store, map_tasks, open_store, read_store  # noqa: F401

PLANNERS = ("ql", "dijkstra", "astar", "bfs", "optimal", "energy")
"""Planner names of the studies built on runs: those of `planners.PLANNER_NAMES`, and ``energy``: the
exact optimum under the spec's (calibrated) reward weights."""
SPEC_PLANNERS = PLANNERS + ("tour",)
"""Planner names a spec may use: `PLANNERS` and ``tour``, the many-target planner (`qlmujoco.tour`)
of the grid study on maps past the tabular MDP."""
PATH_FIELDS = ("planned_ok", "plan_failure", "forward_moves", "path_length_m", "turns", "turns_after_first_move",
               "turn_actions", "in_place_turns", "corner_turns")
"""The planned path's fields; ``in_place_turns`` + ``corner_turns`` = ``turns`` (`metrics.turn_kinds`)."""
SPEC_FIELDS = ("key", "map", "planner", "controller", "row", "col", "heading", "seed", "turn_penalty",
               "forward_cost", "turn_cost", "variant", "moves")
RECORD_FIELDS = SPEC_FIELDS + PATH_FIELDS + SIM_FIELDS
"""The fields of a run's record (besides its ``digest``)."""


RUN_MODULES = ("grid", "mdp", "diagonal", "qlearning", "search", "exact", "planners", "tour", "path", "metrics", "scene", "robot",
               "control", "energy", "drive", "simulate", "batch", "runs")
"""The modules of qlmujoco whose code a run's record depends on (map to record)."""


def _code_hash() -> str:
    root = FilePath(__file__).resolve().parent
    h = hashlib.sha256()
    model = [f for f in sorted(ROBOT_DIR.rglob("*")) if f.suffix not in (".md", ".pyc") and "__pycache__" not in f.parts]
    files = [root / f"{m}.py" for m in RUN_MODULES] + model
    for f in files:
        if f.is_file():
            h.update(f.name.encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


CODE_HASH = _code_hash()
"""Hash of the `RUN_MODULES` and of the robot model folder `scene.ROBOT_DIR` (its README and byte code aside): part of every run key, so a record made by
other code is never reused (an edit to the report or the renderer keeps the store valid)."""


@dataclass(frozen=True)
class RunSpec:
    """The inputs of one simulation run.

    Attributes:
        map_name: a map name for `grid.load_map`.
        map_hash: `GridMap.content_hash` of that map.
        planner: one of `PLANNERS`.
        controller: ``"vector_field"`` or ``"waypoint"``.
        start: (row, col, heading).
        weights: the reward weights of the planner's MDP, as `RewardWeights.to_dict()` items.
        schedule: Q-learning schedule (``lars2023`` or ``cba2022``), used by ``ql``.
        episodes: episode budget of the Q-table; None: the schedule's.
        seed: the Q-table's training seed.
        params: model parameters, JSON of `batch.resolve_params` (every value, not only overrides).
        variant: a label of the model parameters (``"nominal"``, ``"rolling_resistance x0.5"``).
        moves: the action model, 4 (orthogonal) or 8 (with diagonals, `qlmujoco.diagonal`; the
            start heading then counts in 45 degrees).
    """

    map_name: str
    map_hash: str
    planner: str
    controller: str
    start: tuple[int, int, int]
    weights: tuple[tuple[str, float], ...]
    schedule: str = "lars2023"
    episodes: int | None = None
    seed: int = 0
    params: str = "{}"
    variant: str = "nominal"
    moves: int = 4
    key: str = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if self.planner not in SPEC_PLANNERS:
            raise ValueError(f"unknown planner {self.planner!r}; choose from {list(SPEC_PLANNERS)}")
        check_controller(self.controller)
        if self.moves not in (4, 8) or (self.moves == 8 and self.planner == "tour"):
            raise ValueError(f"moves must be 4 or 8 (8 not with the tour planner), got {self.moves!r} for {self.planner!r}")
        inputs = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "key"}
        blob = json.dumps([CODE_HASH, inputs], sort_keys=True, default=list)
        object.__setattr__(self, "key", hashlib.sha256(blob.encode()).hexdigest()[:24])

    @property
    def reward_weights(self) -> RewardWeights:
        return RewardWeights(**dict(self.weights))

    @property
    def pose(self) -> Pose:
        return Pose(*self.start, self.moves)

    def describe(self) -> dict:
        """The spec's columns of a record (`SPEC_FIELDS`)."""
        w = self.reward_weights
        return {"key": self.key, "map": self.map_name, "planner": self.planner, "controller": self.controller,
                "row": self.start[0], "col": self.start[1], "heading": self.start[2], "seed": self.seed,
                "turn_penalty": -w.turn, "forward_cost": w.forward_cost, "turn_cost": w.turn_cost,
                "variant": self.variant, "moves": self.moves}


def make_spec(grid_map: GridMap, planner: str, controller: str, start: Pose | tuple, weights: RewardWeights, *,
              schedule: str = "lars2023", episodes: int | None = None, seed: int = 0,
              params: Mapping | None = None, variant: str = "nominal", moves: int = 4) -> RunSpec:
    """A `RunSpec` on ``grid_map``; ``params`` are resolved model parameters (`batch.resolve_params`)."""
    if isinstance(start, Pose):
        start = (start.row, start.col, start.heading)
    start = tuple(int(v) for v in start)
    return RunSpec(grid_map.name, grid_map.content_hash, planner, controller, start,
                   tuple(sorted(weights.to_dict().items())), schedule, episodes, seed,
                   json.dumps(params or {}, sort_keys=True), variant, moves)


class Planning:
    """Plans `RunSpec`s, with one map, MDP and Q-table per distinct input (trained on first use).

    ``maps`` may hold maps that `load_map` cannot find by name (parsed in a test); a Q-table trained
    elsewhere can be handed in with `add_table`.
    """

    def __init__(self, maps: Iterable[GridMap] = ()):
        self.maps = {m.name: m for m in maps}
        self.mdps: dict = {}
        self.tables: dict = {}
        self.tours: dict = {}
        self.costs: dict = {}

    def grid_map(self, spec: RunSpec) -> GridMap:
        if spec.map_name not in self.maps:
            self.maps[spec.map_name] = load_map(spec.map_name)
        m = self.maps[spec.map_name]
        if m.content_hash != spec.map_hash:
            raise ValueError(f"map {spec.map_name!r} has changed since the spec was made (hash "
                             f"{m.content_hash[:12]}, spec {spec.map_hash[:12]})")
        return m

    def mdp(self, spec: RunSpec) -> MDP:
        key = (spec.map_hash, spec.weights, spec.moves)
        if key not in self.mdps:
            self.mdps[key] = build_mdp(self.grid_map(spec), spec.reward_weights, moves=spec.moves)
        return self.mdps[key]

    def _table_key(self, spec: RunSpec) -> tuple:
        return (spec.map_hash, spec.weights, spec.schedule, spec.episodes, spec.seed, spec.moves)

    def add_table(self, spec: RunSpec, q: np.ndarray) -> None:
        """Use ``q`` for every ``ql`` spec with ``spec``'s map, weights, schedule, episodes and seed."""
        self.tables[self._table_key(spec)] = q

    def table(self, spec: RunSpec) -> np.ndarray:
        from .qlearning import QLearningConfig, train

        key = self._table_key(spec)
        if key not in self.tables:
            overrides = {} if spec.episodes is None else {"episodes": spec.episodes}
            config = QLearningConfig.preset(spec.schedule, **overrides)
            self.tables[key] = train(self.mdp(spec), config, seed=spec.seed).q
        return self.tables[key]

    def plan(self, spec: RunSpec) -> Path:
        from .planners import plan_greedy, plan_optimal, plan_ql
        from .qlearning import QLearningConfig

        if spec.planner == "ql":
            max_steps = QLearningConfig.preset(spec.schedule).max_steps
            return plan_ql(self.mdp(spec), self.table(spec), spec.pose, max_steps)
        if spec.planner in ("optimal", "energy"):  # one backward pass per MDP, then a walk per start
            from .exact import optimal_costs

            mdp = self.mdp(spec)
            if mdp.action_cost is not None:  # the eight-move MDP: a search per start (`planners.plan_optimal`)
                return plan_optimal(mdp, spec.pose)
            key = (spec.map_hash, spec.weights, spec.moves)
            if key not in self.costs:
                self.costs[key] = optimal_costs(mdp)
            return plan_optimal(mdp, spec.pose, self.costs[key])
        if spec.planner == "tour":
            from .tour import prepare_tour

            key = (spec.map_hash, spec.weights)
            if key not in self.tours:
                self.tours[key] = prepare_tour(self.grid_map(spec), spec.reward_weights)
            return self.tours[key](spec.pose)
        return plan_greedy(self.grid_map(spec), spec.pose, spec.planner, spec.moves)


def path_columns(path: Path, grid_map: GridMap, weights: RewardWeights) -> dict:
    """The planned path's columns of a record (`PATH_FIELDS`)."""
    m = path_metrics(path, grid_map.cell_size, weights, obstacles=grid_map.obstacles)
    in_place, corners = turn_kinds(path.start.heading, [int(h) for h in path.move_headings()], path.start.n_headings)
    return {"planned_ok": path.success, "plan_failure": path.failure or "", "forward_moves": m.forward_moves,
            "path_length_m": m.length_m, "turns": m.turns, "turns_after_first_move": m.turns_after_first_move,
            "turn_actions": m.turn_actions, "in_place_turns": in_place, "corner_turns": corners}


# ----------------------------------------------------------------------------------------------


def _sim_key(grid_map: GridMap, path: Path, spec: RunSpec) -> str:
    h = hashlib.sha256()
    h.update(json.dumps([grid_map.content_hash, list(spec.start), spec.controller, spec.params]).encode())
    h.update(np.ascontiguousarray(path.actions, dtype=np.int8).tobytes())
    return h.hexdigest()


def run_specs(specs: Sequence[RunSpec], store: str | os.PathLike, *, planning: Planning | None = None,
              resume: bool = False, backend: str = "process", jobs: int | None = None, address: str | None = None,
              progress: Callable[[int, int], None] | None = None, quiet: bool = False,
              reuse: Sequence[Mapping] = ()) -> list[dict]:
    """One record per spec, in order: those already in ``store`` (with ``resume``) or in ``reuse``
    (records this study made in an earlier call), the others planned here and simulated on
    ``backend``, each appended to ``store`` as it finishes. The store is never emptied; a study
    that completes calls `store.keep_only` with its keys.

    Args:
        progress: called as ``progress(finished, total)`` with the number of simulations to run
            before the first one and after each one.
        quiet: do not say on stderr how many runs a resume found on disk.

    Returns:
        Records with the fields `SPEC_FIELDS`, `PATH_FIELDS` and `batch.SIM_FIELDS`.
    """
    planning = planning or Planning()
    store = FilePath(store)
    done = load_store(store, RECORD_FIELDS) if resume else {}
    done.update((r["key"], dict(r)) for r in reuse)
    todo: dict[str, RunSpec] = {}
    for s in specs:
        if s.key not in done:
            todo.setdefault(s.key, s)
    if resume and not quiet:
        print(f"resume: {len(set(s.key for s in specs)) - len(todo)} runs on disk in {store}, {len(todo)} to run",
              file=sys.stderr)
    groups: dict[str, list[tuple[RunSpec, dict]]] = {}
    tasks, task_keys = [], []
    for spec in todo.values():
        grid_map = planning.grid_map(spec)
        path = planning.plan(spec)
        head = {**spec.describe(), **path_columns(path, grid_map, spec.reward_weights)}
        key = _sim_key(grid_map, path, spec)
        if key not in groups:
            groups[key] = []
            tasks.append((grid_map, path, spec.controller, json.loads(spec.params) or None))
            task_keys.append(key)
        groups[key].append((spec, head))
    with open_store(store) as save:
        if progress:
            progress(0, len(tasks))
        with closing(map_tasks(simulate_task, tasks, backend, jobs, address)) as sims:
            for n, (i, sim) in enumerate(sims, 1):  # an exception here stops the workers (closing)
                for spec, head in groups[task_keys[i]]:
                    done[spec.key] = save({**head, **sim})
                if progress:
                    progress(n, len(tasks))
    return [done[s.key] for s in specs]
