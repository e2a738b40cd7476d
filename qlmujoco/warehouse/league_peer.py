"""The peer check against the League's own start kit: its count of finished tasks against ours.

Two halves:

* `StartKitPlanner`: a planner for the start kit's Python binding (2023 League, tag
  ``2023-archive``, built with ``cmake -DPYTHON=true``): the start kit imports a module
  ``pyMAPFPlanner`` with a class ``pyMAPFPlanner``; `write_shim` writes that module, which hands
  every ``plan`` call to one of our lifelong planners (PIBT by default) and turns its next
  (cell, heading) per robot into the start kit's actions (FW, CR, CCR, W). The start kit then
  owns the clock, the tasks and the rules, and counts ``numTaskFinished`` in its output JSON.
* `replay`: the start kit's ``actualPaths`` (the actions it executed, per robot) driven through
  our simulator (`qlmujoco.warehouse.lifelong`) as a planner that returns them step by step. Our
  count of finished tasks must equal the start kit's ``numTaskFinished`` if our reading of its
  reveal, assignment and arrival rules is right; and our validator must accept every executed step.

``python -m qlmujoco.warehouse.league_peer PROBLEM.json OUTPUT.json`` prints both counts.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path as FilePath

import numpy as np

ACTIONS = "FRCW"  # the start kit's letters: forward, clockwise, counter-clockwise, wait
SHIM = '''"""Written by qlmujoco.warehouse.league_peer.write_shim: the start kit's planner is ours."""
import MAPF  # noqa: F401  (registers the binding's types before the start kit passes its environment)
from qlmujoco.warehouse.league_peer import StartKitPlanner as pyMAPFPlanner  # noqa: F401
'''


class StartKitPlanner:
    """The start kit's ``pyMAPFPlanner`` interface around one of our planners (module docstring)."""

    def __init__(self, pyenv=None, method: str = "pibt", seed: int = 0) -> None:
        self.env = pyenv.env if pyenv is not None else None
        self.method, self.seed, self.planner = method, seed, None

    def initialize(self, preprocess_time_limit: int) -> bool:
        from qlmujoco.mapf.graph import grid_graph
        from qlmujoco.warehouse.planners import make_planner

        env = self.env
        free = np.array(env.map, dtype=np.int64).reshape(env.rows, env.cols) == 0
        self.graph = grid_graph(free)
        self.planner = make_planner(self.method)
        self.planner.reset(self.graph, "rotation", env.num_of_agents, self.seed)
        return True

    def plan(self, time_limit):
        import MAPF  # the start kit's binding, present only inside it

        env = self.env
        pos = np.array([s.location for s in env.curr_states], dtype=np.int32)
        head = np.array([s.orientation for s in env.curr_states], dtype=np.int8)
        goals = np.array([g[0][0] if len(g) else p for g, p in zip(env.goal_locations, pos)], dtype=np.int32)
        nxt, nhead = self.planner.step(pos, head, goals, float(time_limit))
        kinds = actions_of(pos, head, np.asarray(nxt), np.asarray(nhead))
        table = {"F": MAPF.Action.FW, "R": MAPF.Action.CR, "C": MAPF.Action.CCR, "W": MAPF.Action.W}
        return [table[k] for k in kinds]


def actions_of(pos, head, nxt, nhead) -> list[str]:
    """The start kit's action letter of each robot's step (cell, heading) -> (next cell, next heading)."""
    out = []
    for p, h, q, g in zip(pos.tolist(), head.tolist(), nxt.tolist(), nhead.tolist()):
        out.append("F" if q != p else "R" if g == (h + 1) % 4 else "C" if g == (h + 3) % 4 else "W")
    return out


def write_shim(folder: str | FilePath) -> FilePath:
    """Write the ``pyMAPFPlanner`` module the start kit imports into ``folder``."""
    path = FilePath(folder) / "pyMAPFPlanner.py"
    path.write_text(SHIM)
    return path


class Replay:
    """A lifelong planner that plays back the start kit's executed actions (module docstring)."""

    name = "startkit-replay"

    def __init__(self, actions: list[list[str]]):
        self.actions = actions

    def reset(self, graph, action_model, n_robots, seed) -> None:
        self.graph, self.t = graph, 0

    def step(self, positions, headings, goals, time_limit_s):
        nxt, nh = positions.copy(), headings.copy()
        for i, a in enumerate(row[self.t] for row in self.actions):
            if a == "F":
                nxt[i] = self.graph.neighbors[positions[i], headings[i]]
            elif a == "R":
                nh[i] = (headings[i] + 1) % 4
            elif a == "C":
                nh[i] = (headings[i] + 3) % 4
        self.t += 1
        return nxt, nh


def replay(problem_json: str | FilePath, output_json: str | FilePath) -> dict:
    """Our count of the start kit's executed run, beside its own (module docstring)."""
    from .lifelong import run_lifelong
    from .league import read_league

    out = json.loads(FilePath(output_json).read_text())
    actions = [row.split(",") for row in out["actualPaths"]]
    problem = read_league(problem_json, robots=int(out["teamSize"]))
    result = run_lifelong(problem, Replay(actions), steps=len(actions[0]), time_limit_s=1e9, bound=False)
    return {"startkit_tasks_finished": int(out["numTaskFinished"]), "ours_replayed": result.tasks_finished,
            "steps": len(actions[0]), "robots": int(out["teamSize"]), "valid": result.valid,
            "violations": [v.kind for v in result.violations], "startkit_all_valid": out.get("AllValid")}


if __name__ == "__main__":
    print(json.dumps(replay(sys.argv[1], sys.argv[2]), indent=2))
