"""Degenerate layouts and bad input never crash the interpreter in the fleet's compiled kernels:
training, the executor, the centralized planners and the environment either work or raise a clean
Python error naming the parameter. Run in a subprocess, so that a segfault (exit -11 / 139) fails
the test instead of killing pytest (before the checks, a (10, 5) Q-table segfaulted run_policy in
3 runs of 4)."""

from driver_helpers import run_driver

# layout text -> "ok" (every step runs) or the start of the clean error's message
LAYOUTS = {
    "floor: 0\nSa\n": "ok",  # two cells, both special: robots can never move out of the way
    "floor: 0\nS.a\n": "ok",  # one corridor
    "floor: 0\nS.a\n.E.\nfloor: 1\n.b.\n.E.\n": "ok",  # a channel on the border, a delivery point upstairs
    "floor: 0\nSSS\nabc\n": "ok",  # every cell a bay or a delivery point
    "floor: 0\nS#a\n": "MapError",  # the bay cut off
    "floor: 0\nS\n": "MapError",  # no delivery point
    "floor: 0\na\n": "MapError",  # no bay
    "floor: 0\n#\n": "MapError",
}

DRIVER = r"""
import json, sys
import numpy as np
from qlmujoco.grid import MapError
from qlmujoco.fleet.layout import parse_library
from qlmujoco.fleet.rules import Rewards, n_states
from qlmujoco.fleet.tasks import Books, Task, evaluation_tasks
from qlmujoco.fleet.executor import run_policy, run_from_positions
from qlmujoco.fleet.train import TrainConfig, train_curriculum, train_plain
from qlmujoco.fleet.bound import lower_bound
from qlmujoco.fleet.centralized import METHODS, run_centralized
from qlmujoco.fleet.env import LibraryFleetEnv

def run(text):
    try:
        lib = parse_library(text)
    except MapError as exc:
        return "MapError: " + str(exc)
    most = min(3, lib.n_nodes)
    config = TrainConfig(episode_scale=0.02, fleet_levels=((most, 2, 20),))
    q = train_curriculum(lib, config, seed=1).q
    train_plain(lib, 30, seed=1)
    for n in range(1, most + 1):
        for task in evaluation_tasks(lib, n, n_runs=3, n_books=2, seed=0):
            run = run_policy(lib, q, task, max_steps=30)
            assert run.success or run.failure
            for method in METHODS:
                run_centralized(lib, task, n, method, budget_s=None, max_steps=30, max_nodes=5)
            lower_bound(lib, task)
        env = LibraryFleetEnv(lib, n_robots=n, n_books=2, max_steps=5)
        env.reset(seed=0)
        while env.agents:
            env.step({a: 4 for a in env.agents})
    return "ok"

def guards():
    # Bad input to the compiled kernels' entry points: each must raise ValueError or TypeError.
    lib = parse_library("floor: 0\nS.a\n...\n")
    S = n_states(lib)
    q = np.zeros((S, 5))
    task = Task(Books([0], [0]), [1])
    nan_q = np.full((S, 5), np.nan)
    calls = {
        "run_policy q (10, 5)": lambda: run_policy(lib, np.zeros((10, 5)), task),
        "run_policy q (S, 3)": lambda: run_policy(lib, np.zeros((S, 3)), task),
        "run_policy q (S * 5,)": lambda: run_policy(lib, np.zeros(S * 5), task),
        "run_policy q bool": lambda: run_policy(lib, np.zeros((S, 5), dtype=bool), task),
        "run_policy q NaN": lambda: run_policy(lib, nan_q, task),
        "run_policy max_steps -5": lambda: run_policy(lib, q, task, max_steps=-5),
        "run_policy max_steps 0": lambda: run_policy(lib, q, task, max_steps=0),
        "run_policy max_steps 2.5": lambda: run_policy(lib, q, task, max_steps=2.5),
        "run_policy start off the map": lambda: run_policy(lib, q, Task(Books([0], [0]), [999])),
        "run_policy negative start": lambda: run_policy(lib, q, Task(Books([0], [0]), [-1])),
        "run_policy book bay off": lambda: run_policy(lib, q, Task(Books([7], [0]), [1])),
        "run_policy n_cells 0": lambda: run_policy(lib, q, task, rewards=Rewards(n_cells=0)),
        "run_policy not a task": lambda: run_policy(lib, q, [1]),
        "run_policy not a library": lambda: run_policy("library_2floor", q, task),
        "run_from_positions float": lambda: run_from_positions(lib, task.books, np.array([[1.5]])),
        "run_from_positions off": lambda: run_from_positions(lib, task.books, np.array([[1], [99]])),
        "run_from_positions max_steps": lambda: run_from_positions(lib, task.books, np.array([[1]]), max_steps=-1),
        "Books fraction": lambda: Books([0.5], [0]),
        "Task fraction": lambda: Task(Books([0], [0]), [1.5]),
        "train_plain episodes -5": lambda: train_plain(lib, -5),
        "train_plain episodes 2.5": lambda: train_plain(lib, 2.5),
        "train_plain seed -1": lambda: train_plain(lib, 5, seed=-1),
        "train_plain seed 2**64": lambda: train_plain(lib, 5, seed=2**64),
        # more robots than cells: distinct start nodes could never be drawn (the episode loop would spin)
        "train more robots than cells": lambda: train_curriculum(lib, TrainConfig(fleet_levels=((107, 3, 5),)), stages=(4,)),
        "train fleet level without books": lambda: train_curriculum(lib, TrainConfig(fleet_levels=((2, 0, 5),)), stages=(4,)),
        "train unknown stage": lambda: train_curriculum(lib, stages=(5,)),
        "train n_cells NaN": lambda: train_plain(lib, 5, TrainConfig(rewards=Rewards(n_cells=float("nan")))),
        "env task start off": lambda: LibraryFleetEnv(lib, n_robots=1).reset(options={"task": Task(Books([0], [0]), [50])}),
        "centralized start off": lambda: run_centralized(lib, Books([0], [0]), 1, "cbs", budget_s=None, starts=[50]),
        "centralized max_steps": lambda: run_centralized(lib, task, 1, "cbs", budget_s=None, max_steps=-1),
    }
    out = {}
    for name, call in calls.items():
        print("guard", name, flush=True)
        try:
            call()
            out[name] = "no error"
        except (ValueError, TypeError) as exc:
            out[name] = "error: " + str(exc)
    return out
"""


def test_degenerate_layouts_and_bad_input_never_crash_the_fleet_kernels():
    outcome, guards = run_driver(DRIVER, LAYOUTS, 600, "step")
    assert {name: got.split(":")[0] for name, got in guards.items()} == {name: "error" for name in guards}, guards
    for name, got in guards.items():
        assert "\n" not in got, (name, got)  # one line
    # the parameter is named
    assert "q: the fleet's Q-table" in guards["run_policy q (10, 5)"]
    assert "single-robot table has 3 actions" in guards["run_policy q (S, 3)"]
    assert guards["run_policy max_steps -5"] == "error: max_steps must be at least 1, got -5"
    assert "task.starts" in guards["run_policy start off the map"]
    assert "robots must be in 1..6" in guards["train more robots than cells"]
    for text, expected in LAYOUTS.items():
        got = outcome[text]
        assert got.startswith(expected), (text, got)
        assert "\n" not in got, (text, got)
