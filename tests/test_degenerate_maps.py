"""Degenerate maps never crash the interpreter: training, value iteration, every planner and the
environment either work or raise a clean Python error. Run in a subprocess, so that a segfault in
compiled code (exit -11 / 139) fails the test instead of killing pytest."""

import subprocess
import sys

from driver_helpers import run_driver

# map text -> what must happen: "ok" (every step runs) or the start of the clean error's message.
CASES = {
    "1": "ok",  # 1 x 1: the only free cell is the only target; no non-terminal valid state
    "1#": "ok",  # the same with an obstacle
    "12\n34": "ok",  # every free cell is a target
    "12345678": "ok",  # one corridor of targets, the most targets allowed
    "1......2": "ok",  # one corridor
    "1\n.\n.\n2": "ok",  # one vertical corridor
    "1#..\n##..": "ok",  # every non-target free cell is cut off from the targets
    "1#2": "MapError",  # the targets are cut off from each other
    "#": "MapError",  # no target
    "#.": "MapError",
    "123456789": "ok",  # nine digits, the most a grid marks (a targets: header holds more; the MDP 16)
}

DRIVER = r"""
import json, sys
import numpy as np
from qlmujoco.grid import parse_map, MapError
from qlmujoco.mdp import build_mdp
from qlmujoco.env import GridNavEnv
from qlmujoco.exact import value_iteration
from qlmujoco.path import Pose
from qlmujoco.planners import planners_for, plan_ql
from qlmujoco.qlearning import QLearningConfig, train

def run(text):
    try:
        grid_map = parse_map(text)
    except MapError as exc:
        return "MapError: " + str(exc)
    mdp = build_mdp(grid_map)
    lars = train(mdp, QLearningConfig.preset("lars2023", episodes=300, check_every=100, max_steps=40), seed=1)
    cba = train(mdp, QLearningConfig.preset("cba2022", episodes=300, max_steps=40), seed=1)
    q_star = value_iteration(mdp, 0.99)
    planners = planners_for(mdp, lars.q, max_steps=40)
    for r, c in grid_map.free_cells:
        for h in range(4):
            start = Pose(r, c, h)
            for name, plan in planners.items():
                path = plan(start)
                assert path.success or path.failure, name
            plan_ql(mdp, cba.q, start, 40)
            plan_ql(mdp, q_star, start, 40)
    env = GridNavEnv(mdp, max_steps=5)
    try:
        env.reset(seed=0)
    except ValueError as exc:
        pass  # no non-terminal start state: a clean error
    env.reset(options={"start": Pose(*grid_map.free_cells[0], 0)})
    return "ok"

def guards():
    # Out-of-range input to the compiled kernels: each must raise ValueError, not read past an array.
    from qlmujoco.search import shortest_path, BFS, DIJKSTRA, ASTAR
    from qlmujoco.planners import drive_cells
    from qlmujoco.exact import optimal_actions
    from qlmujoco.qlearning import greedy_rollout, not_converged
    mdp = build_mdp(parse_map("1.\n.2"))
    obstacles = mdp.grid_map.obstacles
    q = np.zeros((mdp.n_states, 3))
    calls = {
        **{f"search {m} start": (lambda m=m: shortest_path(m, obstacles, 5, 0, 1, 1)) for m in (BFS, DIJKSTRA, ASTAR)},
        **{f"search {m} goal": (lambda m=m: shortest_path(m, obstacles, 0, 0, -1, 1)) for m in (BFS, DIJKSTRA, ASTAR)},
        "drive_cells empty": lambda: drive_cells(np.empty((0, 2), np.int64), 0),
        "drive_cells jump": lambda: drive_cells(np.array([[0, 0], [1, 1]], np.int64), 0),
        "optimal_actions": lambda: optimal_actions(mdp, mdp.n_states),
        "rollout start": lambda: greedy_rollout(mdp.next_state, mdp.collision, mdp.terminal, q, mdp.n_states,
                                                5, np.empty(6, np.int64), np.empty(5, np.int8)),
        "rollout buffers": lambda: greedy_rollout(mdp.next_state, mdp.collision, mdp.terminal, q, 0,
                                                  5, np.empty(2, np.int64), np.empty(1, np.int8)),
        "not_converged candidates": lambda: not_converged(mdp, q, np.array([-1]), 5),
        "plan_ql shape": lambda: plan_ql(mdp, q[:10], Pose(0, 0, 0)),
    }
    out = {}
    for name, call in calls.items():
        try:
            call()
            out[name] = "no error"
        except ValueError as exc:
            out[name] = "ValueError"
    return out
"""


def test_degenerate_maps_train_and_plan_without_crashing():
    outcome, guards = run_driver(DRIVER, CASES, 300, "map")
    assert guards == {name: "ValueError" for name in guards}
    for text, expected in CASES.items():
        got = outcome[text]
        assert got.startswith(expected), (text, got)
        assert "\n" not in got, (text, got)  # a one-line message


def test_a_1x1_map_gives_every_planner_an_empty_successful_path():
    """The 1 x 1 map `1` through the whole chain in a fresh interpreter; the start is on the only
    target, so every planner's path is empty and successful."""
    code = (
        "from qlmujoco.grid import parse_map; from qlmujoco.mdp import build_mdp; "
        "from qlmujoco.qlearning import train, QLearningConfig; from qlmujoco.planners import planners_for; "
        "from qlmujoco.path import Pose; mdp = build_mdp(parse_map('1')); "
        "q = train(mdp, QLearningConfig.preset('lars2023', episodes=50, check_every=10)).q; "
        "print([(n, p(Pose(0, 0, 2)).success, len(p(Pose(0, 0, 2)).actions)) for n, p in planners_for(mdp, q).items()])"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    expected = [(name, True, 0) for name in ("ql", "dijkstra", "astar", "bfs", "optimal")]
    assert proc.stdout.strip() == repr(expected)
