"""Speed of the large-fleet planners, one lifelong step at a time: prints a table, asserts nothing.

On a seeded `qlmujoco.layouts.warehouse_layout` (100 x 100 by default) robots start on distinct
free cells with distinct goals, drawn from the seed; a robot on its goal gets a new one, a free
cell no other robot is heading for. Each planner runs ``--steps`` steps (``--lacam-steps`` for
LaCAM, whose steps use up to 0.8 of the ``--time-limit``) and the table gives, per action model
and fleet size, the median and 99th percentile of the planning time of a step (the first step,
which computes every robot's distance table, is left out and shown apart), the goals reached per
step, and for LaCAM how many steps its search finished (the others fell back to PIBT's step).
Each step is checked for the two conflicts that never may happen (two robots on one cell, two
trading cells) by a quick check of this benchmark's own; `qlmujoco.mapf`'s validator is the
full one.

Run: ``python -m experiments.benchmark_mapf [--robots 100 400 1000] [--lacam-robots 100 400]``.
The kernels are loaded (or compiled) before any timing starts. The machine may be shared: the
load average is printed beside the times.
"""

from __future__ import annotations

import time

import numpy as np

from . import commands
from .common import OneLineParser, count, describe_load, finite, markdown_table
from qlmujoco.layouts import warehouse_layout
from qlmujoco.mapf.graph import grid_graph
from qlmujoco.mapf.lacam import LaCAMPlanner
from qlmujoco.mapf.pibt import PIBTPlanner


def warehouse_graph(size: int, seed: int):
    """The grid graph of a seeded ``size`` x ``size`` warehouse layout."""
    return grid_graph(~warehouse_layout(size, size, 1, seed=seed).obstacles)


def lifelong_run(planner, graph, action_model: str, n: int, steps: int, seed: int, time_limit_s: float) -> dict:
    """``steps`` lifelong steps of ``planner``; returns per-step times (s), goals reached,
    statuses (LaCAM's) and conflicts found."""
    rng = np.random.default_rng(seed)
    cells = np.flatnonzero(graph.free)
    if n > cells.size // 2:
        raise ValueError(f"{n} robots need at least {2 * n} free cells, the map has {cells.size}")
    pos = rng.choice(cells, n, replace=False).astype(np.int32)
    goals = rng.choice(np.setdiff1d(cells, pos), n, replace=False)
    head = rng.integers(0, 4, n).astype(np.int8) if action_model == "rotation" else None
    planner.reset(graph, action_model, n, seed)
    times, statuses, reached, conflicts = [], [], 0, 0
    for _ in range(steps):
        t0 = time.perf_counter()
        nxt, head = planner.step(pos, head, goals, time_limit_s)
        times.append(time.perf_counter() - t0)
        statuses.append(getattr(planner, "last_status", ""))
        conflicts += quick_conflicts(pos, nxt)
        pos = nxt
        arrived = np.flatnonzero(pos == goals)
        reached += arrived.size
        if arrived.size:
            pool = np.setdiff1d(cells, goals)
            goals[arrived] = rng.choice(pool, arrived.size, replace=False)
    return {"times": np.array(times), "statuses": statuses, "reached": reached, "conflicts": conflicts}


def quick_conflicts(pos: np.ndarray, nxt: np.ndarray) -> int:
    """Vertex conflicts (robots beyond the first on a cell) plus swaps (pairs trading cells)."""
    vertex = nxt.size - np.unique(nxt).size
    holder = {int(c): i for i, c in enumerate(pos)}
    swaps = 0
    for i in np.flatnonzero(nxt != pos):
        j = holder.get(int(nxt[i]))
        swaps += j is not None and j > i and nxt[j] == pos[i]
    return int(vertex + swaps)


def row(method: str, model: str, n: int, run: dict, steps: int) -> list:
    t = run["times"][1:] * 1000
    solved = sum(s in ("solved", "at_goals") for s in run["statuses"])
    return [method, model, n, f"{np.median(t):.2f}", f"{np.percentile(t, 99):.2f}", f"{run['times'][0] * 1000:.0f}",
            f"{run['reached'] / steps:.2f}", f"{solved}/{steps}" if method == "lacam" else "-", run["conflicts"]]


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("benchmark_mapf"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=count("--robots"), nargs="+", default=[100, 400, 1000],
                    help="PIBT fleet sizes (default 100 400 1000)")
    ap.add_argument("--lacam-robots", type=count("--lacam-robots", low=0), nargs="+", default=[100, 400],
                    help="LaCAM fleet sizes (default 100 400; 0 for none)")
    ap.add_argument("--models", nargs="+", choices=["grid4", "rotation"], default=["grid4", "rotation"],
                    help="action models (default both)")
    ap.add_argument("--size", type=count("--size", low=10), default=100, help="warehouse side in cells (default 100)")
    ap.add_argument("--steps", type=count("--steps", low=2), default=100, help="PIBT steps per run (default 100)")
    ap.add_argument("--lacam-steps", type=count("--lacam-steps", low=2), default=20,
                    help="LaCAM steps per run (default 20)")
    ap.add_argument("--time-limit", type=finite("--time-limit", 0), default=1.0,
                    help="planning time limit per step in seconds (default 1, the League's)")
    ap.add_argument("--seed", type=count("--seed", low=0), default=0, help="map and fleet seed (default 0)")
    args = ap.parse_args(argv)
    graph = warehouse_graph(args.size, args.seed)
    most = max(args.robots + args.lacam_robots)
    if 2 * most > graph.free.sum():
        ap.error(f"--robots/--lacam-robots: {most} robots need {2 * most} free cells, the {args.size} x {args.size} "
                 f"warehouse has {int(graph.free.sum())}")
    t0 = time.perf_counter()
    for model in args.models:
        lifelong_run(PIBTPlanner(), warehouse_graph(12, 0), model, 4, 2, 0, 1.0)  # load the kernels
    print(f"kernels ready in {time.perf_counter() - t0:.1f} s; {args.size} x {args.size} warehouse "
          f"(seed {args.seed}), {int(graph.free.sum())} free cells; {describe_load()}", flush=True)
    rows = []
    for model in args.models:
        for n in args.robots:
            rows.append(row("pibt", model, n, lifelong_run(PIBTPlanner(), graph, model, n, args.steps, args.seed,
                                                            args.time_limit), args.steps))
            print(markdown_table(HEADER, rows[-1:]).splitlines()[-1], flush=True)
        for n in (k for k in args.lacam_robots if k > 0):
            rows.append(row("lacam", model, n, lifelong_run(LaCAMPlanner(), graph, model, n, args.lacam_steps,
                                                             args.seed, args.time_limit), args.lacam_steps))
            print(markdown_table(HEADER, rows[-1:]).splitlines()[-1], flush=True)
    print()
    print(markdown_table(HEADER, rows))
    print(f"\n{describe_load()}")


HEADER = ["planner", "model", "robots", "step ms median", "step ms p99", "first step ms", "goals / step",
          "searches finished", "conflicts"]

if __name__ == "__main__":
    main()
