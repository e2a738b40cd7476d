"""The lifelong planners by name, and prioritized planning and CBS wrapped in the same convention.

Every planner follows the MAPF helpers' convention: ``reset(graph, action_model, n_robots, seed)``,
then each step ``step(positions, headings, goals, time_limit_s) -> (next_positions, next_headings)``,
and ``name``. PIBT (`qlmujoco.mapf.pibt`) and LaCAM or the windowed planner are the whplan
helper's; prioritized planning and CBS (`qlmujoco.mapf.prioritized`, `qlmujoco.mapf.cbs`, moved
there from `qlmujoco.fleet.centralized`) are one-shot solvers, wrapped here as rolling planners:

* `PrioritizedPlanner`: every step, plan every robot from where it stands to its goal in index
  order (Silver 2005: each against the paths of those before it, robots resting at their goals),
  and make the first move of each path. A robot whose goal an earlier robot already holds, or
  whose goal another robot stands on, is planned to stay this step (robots rest at their goals in
  these solvers, so two equal goals, or a goal under a robot with nowhere to go, have no
  solution). When a robot finds no path the step is a `PlanningTimeout` (every robot waits: the
  prioritized planner is not complete).
* `CBSPlanner`: the same with conflict-based search (Sharon et al. 2015, optimal in sum of costs)
  within the step's time limit; a search that does not finish in it is a `PlanningTimeout`.

Both plan on grid4 moves only (their space-time A* has no headings); the study refuses them with
the rotation model. Following: ``follow="any"`` (the League's rule).

The learned methods (`LEARNED`, issue 22): ``ql_shared`` (chapter 3's shared table with a state
that grows with the floor, `qlmujoco.warehouse.ql_shared`), ``ql_shared_escape`` (the same with the
random back-off of stalled robots), ``ql_shared_pibt`` (the same with a PIBT hand-off while a robot
is stalled), ``ql_fleet`` and ``ql_fleet_escape`` (the same encoding with chapter 3's fleet stage: the
neighbour part stored and learned, `qlmujoco.warehouse.ql_fleet`) and ``ql_eq31`` (eq. 3.1's own table, the library only, `qlmujoco.warehouse.ql_eq31`; ``ql_eq31_bits0``
reads only its states without a robot around); grid4 only.
"""

from __future__ import annotations

import importlib

import numpy as np

from qlmujoco.mapf.graph import PlanningTimeout

METHODS = {
    "pibt": ("qlmujoco.mapf.pibt", "PIBTPlanner"),
    "lacam": ("qlmujoco.mapf.lacam", "LaCAMPlanner"),
    "windowed": ("qlmujoco.mapf.windowed", "WindowedPlanner"),
    "prioritized": ("qlmujoco.warehouse.planners", "PrioritizedPlanner"),
    "cbs": ("qlmujoco.warehouse.planners", "CBSPlanner"),
    "ql_shared": ("qlmujoco.warehouse.ql_shared", "QLSharedPlanner"),
    "ql_shared_escape": ("qlmujoco.warehouse.ql_shared", "QLSharedEscapePlanner"),
    "ql_shared_pibt": ("qlmujoco.warehouse.ql_shared", "QLSharedPIBTPlanner"),
    "ql_fleet": ("qlmujoco.warehouse.ql_fleet", "QLFleetPlanner"),
    "ql_fleet_escape": ("qlmujoco.warehouse.ql_fleet", "QLFleetEscapePlanner"),
    "ql_eq31": ("qlmujoco.warehouse.ql_eq31", "Eq31Planner"),
    "ql_eq31_bits0": ("qlmujoco.warehouse.ql_eq31", "Eq31Bits0Planner"),
}
LEARNED = ("ql_shared", "ql_shared_escape", "ql_shared_pibt", "ql_fleet", "ql_fleet_escape", "ql_eq31", "ql_eq31_bits0")
GRID4_ONLY = ("prioritized", "cbs") + LEARNED
"""The shared-table methods (`qlmujoco.warehouse.ql_shared`, `qlmujoco.warehouse.ql_eq31`): trained
once per layout and seed, their records carry the training's fields."""
LIBRARY_ONLY = ("ql_eq31", "ql_eq31_bits0")


def available_methods() -> list[str]:
    """The methods whose module is installed in this checkout."""
    out = []
    for name, (module, cls) in METHODS.items():
        try:
            getattr(importlib.import_module(module), cls)
        except (ImportError, AttributeError):
            continue
        out.append(name)
    return out


def make_planner(method: str, **options):
    """A fresh planner object of ``method`` (a key of `METHODS`); ``options`` go to a learned
    method's constructor (`LEARNED`: ``table``, ``follow``, ...)."""
    module, cls = METHODS[method]
    return getattr(importlib.import_module(module), cls)(**options)


def _solvers():
    """(prioritized_plan, cbs) of `qlmujoco.mapf`, imported when first used."""
    from qlmujoco.mapf.cbs import cbs
    from qlmujoco.mapf.prioritized import prioritized_plan

    return prioritized_plan, cbs


class _OneShot:
    name = "?"

    def reset(self, graph, action_model, n_robots, seed) -> None:
        if action_model != "grid4":
            raise ValueError(f"{self.name} plans grid4 moves only, not {action_model!r}")
        self.adjacency = tuple(tuple(int(u) for u in row if u >= 0) for row in graph.neighbors)
        self.seed = seed

    def _goals(self, positions: np.ndarray, goals: np.ndarray) -> list[int]:
        """Goals made distinct: a robot whose goal an earlier robot holds, or that stands on the goal
        of another, keeps its cell this step (the robot planned first rests on a goal)."""
        out, held = [], set()
        standing = {int(p): i for i, p in enumerate(positions)}
        for i, (p, g) in enumerate(zip(positions.tolist(), goals.tolist())):
            j = standing.get(g)
            if g in held or (j is not None and j != i):
                g = p
            if g in held:
                raise PlanningTimeout(f"robot {i}: its own cell is another robot's goal")
            held.add(g)
            out.append(g)
        return out

    def _first_moves(self, paths, positions) -> np.ndarray:
        return np.array([path[1] if len(path) > 1 else path[0] for path in paths], dtype=np.int32)


class PrioritizedPlanner(_OneShot):
    """Prioritized planning every step (module docstring)."""

    name = "prioritized"

    def step(self, positions, headings, goals, time_limit_s: float = 1.0):
        prioritized_plan, _ = _solvers()
        paths = prioritized_plan(self.adjacency, [int(p) for p in positions], self._goals(positions, goals),
                                 follow="any")
        if paths is None:
            raise PlanningTimeout("a robot found no path")
        return self._first_moves(paths, positions), headings


class CBSPlanner(_OneShot):
    """Conflict-based search every step, within the time limit (module docstring)."""

    name = "cbs"

    def step(self, positions, headings, goals, time_limit_s: float = 1.0):
        _, cbs = _solvers()
        result = cbs(self.adjacency, [int(p) for p in positions], self._goals(positions, goals),
                     budget_s=time_limit_s, follow="any")
        if result.paths is None:
            raise PlanningTimeout(f"CBS: {result.status} after {result.expanded} nodes")
        return self._first_moves(result.paths, positions), headings
