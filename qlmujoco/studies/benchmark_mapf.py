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

The learned fleet (`qlmujoco.warehouse.ql_shared`, grid4 only) runs on ``--ql-problem`` (the League's
warehouse_small by default: its table is trained for that floor, from the cache in
``results/ql_shared/`` or trained first, the training time printed apart) with ``--ql-robots``
(default 400; issue 22's target: a greedy fleet step of 400 robots in at most 5 ms).

Run: ``python -m experiments.benchmark_mapf [--robots 100 400 1000] [--lacam-robots 100 400] [--ql-robots 400]``.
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
    ap.add_argument("--ql-robots", type=count("--ql-robots", low=0), nargs="+", default=[400],
                    help="ql_shared fleet sizes (default 400; 0 for none), grid4, on --ql-problem")
    ap.add_argument("--ql-problem", default="warehouse_small",
                    help="the floor of ql_shared's table (a warehouse_study problem name; default warehouse_small)")
    args = ap.parse_args(argv)
    ql_graph = _ql_graph(ap, args)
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
    if ql_graph is not None:
        rows += ql_rows(ql_graph, args)
    print()
    print(markdown_table(HEADER, rows))
    print(f"\n{describe_load()}")


def _ql_graph(ap, args):
    """The graph of --ql-problem, checked before any work (None without --ql-robots)."""
    from qlmujoco.warehouse.problem import ProblemError
    from qlmujoco.warehouse.problems import load_problem

    if not [k for k in args.ql_robots if k > 0]:
        return None
    try:
        graph = load_problem(args.ql_problem).graph()
    except ProblemError as exc:
        ap.error(f"--ql-problem {exc}")
    if 2 * max(args.ql_robots) > graph.free.sum():
        ap.error(f"--ql-robots: {max(args.ql_robots)} robots need {2 * max(args.ql_robots)} free cells, "
                 f"{args.ql_problem} has {int(graph.free.sum())}")
    return graph


def ql_rows(graph, args) -> list:
    """ql_shared's greedy fleet step (and with the livelock-breaking rule) at each --ql-robots."""
    from qlmujoco.warehouse.ql_shared import QLSharedEscapePlanner, QLSharedPlanner, cached_table

    t0 = time.perf_counter()
    table = cached_table(graph, args.seed)
    print(f"ql_shared table of {args.ql_problem}: {table.meta['n_states']} states, "
          f"{table.meta['table_bytes'] / 1e6:.1f} MB, trained in {table.meta['training_seconds']:.1f} s; "
          f"ready in {time.perf_counter() - t0:.1f} s; {describe_load()}", flush=True)
    lifelong_run(QLSharedPlanner(), graph, "grid4", 2, 2, args.seed, 1.0)  # load the step kernel
    rows = []
    for n in (k for k in args.ql_robots if k > 0):
        for planner in (QLSharedPlanner(), QLSharedEscapePlanner()):
            rows.append(row(planner.name, "grid4", n, lifelong_run(planner, graph, "grid4", n, args.steps, args.seed,
                                                                    args.time_limit), args.steps))
            print(markdown_table(HEADER, rows[-1:]).splitlines()[-1], flush=True)
    return rows


HEADER = ["planner", "model", "robots", "step ms median", "step ms p99", "first step ms", "goals / step",
          "searches finished", "conflicts"]

if __name__ == "__main__":
    main()
