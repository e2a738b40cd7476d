"""Lifelong warehouse fleets: throughput against robots, against its upper bound, per planner.

    python -m experiments.warehouse_study [--problem FILE.json|NAME] [--robots N ...] [--methods M ...]
        [--steps T] [--seeds S] [--quick] [--jobs N] [--resume] [--backend ray]
        [--simulate [--sim-robots N] [--sim-steps T] [--sim-schedule adg|clock] [--video FILE.mp4]]
        [--lifts teleport|resource [--lift-capacity K] [--lift-call-s S] [--lift-door-s S] [--lift-travel-s S]]

Dissertation section 4.3 discusses where adding robots stops adding work. This study measures it
the way fleet operators do: a lifelong task stream (`qlmujoco.warehouse.lifelong`: tasks revealed
and assigned as the problem says, a planning time limit per step, every step validated by
`qlmujoco.mapf.validator`), on the League of Robot Runners' problems (`qlmujoco.warehouse.league`)
or ours (`qlmujoco.warehouse.problems`), for each method, fleet size and seed. A run whose plan
breaks a rule is a failed run, counted (``valid`` False), never repaired: its throughput counts as
0 in the figures over all runs.

Outputs in ``--out`` (default ``results/warehouse_study/``): ``runs.jsonl`` (the run store
``--resume`` continues), ``summary.json`` (``records``: problem, action_model, method, robots,
seed, steps, tasks_finished, throughput, upper_bound, plan_ms_median, plan_ms_p99, waits_per_task,
livelocks, valid and more; ``aggregates`` over seeds with 95 % t-intervals, the valid share with a
Wilson interval; ``saturation`` per method; ``meta``), ``throughput.png`` (throughput against
robots per method, the upper bound drawn), ``plan_time.png`` (planning time per step against
robots, log axes), ``congestion.png`` (visits per cell of the largest run of the first method).
With ``--simulate``, one more run per method is driven by Pioneers in MuJoCo through an action
dependency graph (`qlmujoco.studies.warehouse_sim`): ``sim.json`` and ``sim_records`` in the summary.
On the two-floor library (``--problem library``) ``--lifts resource`` makes each access channel a
lift car (`qlmujoco.warehouse.lifts.LIFT_RULES`; ``teleport``, a ride in one move, is the default);
its records carry ``lifts``, ``lift_times`` and the lift counts (rides, steps per ride, robot-steps
queued and in a car, moves stopped behind a parked robot).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import time
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .warehouse_sim import add_sim_options, check_sim_options, format_sim_table, run_simulations
from .common import OneLineParser, add_lift_options, add_run_options, check_run_options, count, draw_figures, finite, \
    lift_times, load_average, pyplot, save_figure, study_run
from qlmujoco.intervals import t_interval, wilson_interval

DEFAULT_ROBOTS = (10, 50, 100, 200, 400)
DEFAULT_SEEDS = 3
QUICK = {"robots": (10, 50), "steps": 200, "seeds": 2}
STUDY = "warehouse_study"
RECORD_FIELDS = ("problem", "action_model", "method", "robots", "seed", "steps", "tasks_finished", "throughput",
                 "upper_bound", "plan_ms_median", "plan_ms_p99", "waits_per_task", "livelocks", "valid")
SATURATION_GAIN = 0.05
"""A method saturates at the first fleet size past which one more step of the sweep adds less than
5 % throughput (over every run, invalid ones at 0)."""


def parse_args(argv=None) -> argparse.Namespace:
    from qlmujoco.warehouse.lifelong import DEFAULT_STEPS, DEFAULT_TIME_LIMIT_S, LEAGUE_STEPS
    from qlmujoco.warehouse.planners import METHODS

    ap = OneLineParser(prog=commands.prog(STUDY), description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", default="warehouse_small",
                    help="a League problem file (FILE.json) or a shipped name: warehouse_small (default), "
                         "warehouse_small_N, random_N, maze-example_40, library, wh_RxC_sS")
    ap.add_argument("--robots", type=count("--robots"), nargs="+", default=None,
                    help=f"fleet sizes, the first N of the agents file (default {' '.join(map(str, DEFAULT_ROBOTS))})")
    ap.add_argument("--methods", nargs="+", default=None, metavar="METHOD",
                    help=f"planners of {', '.join(METHODS)} (default: pibt and lacam or windowed, those installed)")
    ap.add_argument("--steps", type=count("--steps"), default=None,
                    help=f"steps of each run (default {DEFAULT_STEPS}; the League runs {LEAGUE_STEPS})")
    ap.add_argument("--seeds", type=count("--seeds"), default=None, help=f"seeds per point (default {DEFAULT_SEEDS})")
    ap.add_argument("--first-seed", type=count("--first-seed", 0), default=0, help="first seed (default 0)")
    ap.add_argument("--time-limit", type=finite("--time-limit", 0), default=DEFAULT_TIME_LIMIT_S,
                    help=f"planning time limit per step, s (default {DEFAULT_TIME_LIMIT_S:g}, the League's)")
    ap.add_argument("--action-model", choices=("problem", "grid4", "rotation"), default="problem",
                    help="moves: the problem's own (League: rotation; default), grid4 or rotation")
    ap.add_argument("--ql-table", type=FilePath, default=None, metavar="FILE",
                    help="ql_shared, ql_shared_escape, ql_shared_pibt: a saved table (results/ql_shared/*.npz) instead of the cached "
                         "one of each seed; refused unless trained on this layout (digest)")
    ap.add_argument("--ql-block", type=count("--ql-block"), default=None,
                    help="ql_shared: block side b of the goal key, cells (default 4)")
    ap.add_argument("--ql-memory-mb", type=finite("--ql-memory-mb", 0), default=None,
                    help="ql_shared: memory budget of the table while training, MB (default 2048); a larger state is refused")
    ap.add_argument("--quick", action="store_true",
                    help=f"under 2 minutes: robots {QUICK['robots']}, {QUICK['steps']} steps, {QUICK['seeds']} seeds, pibt")
    add_run_options(ap, "keep the runs in OUT/runs.jsonl, run the others")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / STUDY, help="output folder")
    add_sim_options(ap)
    add_lift_options(ap, "the two-floor library only, --problem library; methods pibt, lacam, prioritized, cbs; "
                         "qlmujoco.warehouse.lifts.LIFT_RULES")
    args = ap.parse_args(argv)
    check_run_options(ap, args)
    _check_inputs(ap, args)
    check_sim_options(ap, args)
    return args


def _check_inputs(ap, args) -> None:
    """Every bad input refused in one line before any work (module docstring)."""
    from qlmujoco.warehouse.lifelong import DEFAULT_STEPS
    from qlmujoco.warehouse.planners import GRID4_ONLY, METHODS, available_methods
    from qlmujoco.warehouse.problem import ProblemError
    from qlmujoco.warehouse.problems import load_problem

    preset = QUICK if args.quick else {"robots": DEFAULT_ROBOTS, "steps": DEFAULT_STEPS, "seeds": DEFAULT_SEEDS}
    for name, value in preset.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    try:
        problem = load_problem(args.problem)
    except ProblemError as exc:
        ap.error(str(exc))
    for n in args.robots:
        try:
            problem.robots(n)
        except ProblemError as exc:
            ap.error(f"--robots {n}: {exc}")
        if n > problem.n_free:
            ap.error(f"--robots {n}: {problem.source}: teamSize: more robots than the map's {problem.n_free} free cells")
    have = available_methods()
    if args.methods is None:
        args.methods = ["pibt"] if args.quick else [m for m in ("pibt", "lacam", "windowed") if m in have][:2]
    for m in args.methods:
        if m not in METHODS:
            ap.error(f"--methods: {m!r} is not one of {', '.join(METHODS)}")
        if m not in have:
            ap.error(f"--methods: {m} is not installed in this checkout (installed: {', '.join(have) or 'none'})")
    args.model = problem.action_model if args.action_model == "problem" else args.action_model
    if args.model == "rotation" and problem.height == 0:
        ap.error(f"--action-model rotation: {args.problem} is not a grid (the rotation model needs headings)")
    for m in args.methods:
        if m in GRID4_ONLY and args.model != "grid4":
            ap.error(f"--methods {m}: plans grid4 moves only; add --action-model grid4 (the problem's model is "
                     f"{problem.action_model})")
    _check_reachable(ap, problem, max(args.robots))
    _check_learned(ap, args, problem)
    _check_lifts(ap, args, problem)
    args.problem_obj = problem


def _check_lifts(ap, args, problem) -> None:
    """``args.lift_times`` (None for teleport): lifts only where the problem has them, for the
    planners that plan on the graph with seats (`qlmujoco.warehouse.lifts`)."""
    from qlmujoco.warehouse.planners import LEARNED

    args.lift_times = lift_times(ap, args)
    if args.lift_times is None:
        return
    if not problem.extra.get("channels"):
        ap.error(f"--lifts resource: --problem {problem.name} has no lifts (only the two-floor library, --problem "
                 f"library, has access channels)")
    learned = [m for m in args.methods if m in LEARNED]
    if learned:
        ap.error(f"--lifts resource: --methods {learned[0]}: a learned table is trained without the lift cars (the "
                 f"learned fleet with lifts: library_multiagent --lifts resource)")
    if args.simulate:
        ap.error("--lifts resource: the MuJoCo window (--simulate) drives no lift cars")


def _check_reachable(ap, problem, robots: int) -> None:
    """Every start of the fleet and every errand of the task stream in one connected part of the map."""
    from qlmujoco.mapf.graph import UNREACHABLE, distances_to

    graph = problem.graph()
    starts = problem.robots(robots)
    dist = distances_to(graph, int(starts[0]))
    for k, v in enumerate(starts.tolist()):
        if dist[v] >= UNREACHABLE:
            ap.error(f"--robots {robots}: {problem.source}: robot {k}'s start (node {v}) cannot reach robot 0's "
                     f"(node {int(starts[0])}); the map is cut in parts")
    for j, task in enumerate(problem.tasks):
        for v in task:
            if dist[v] >= UNREACHABLE:
                ap.error(f"--problem {problem.name}: {problem.source}: task {j}'s errand at node {v} cannot be reached "
                         f"from the robots' starts (a station or pick face cut off)")


def _check_learned(ap, args, problem) -> None:
    """The learned methods' inputs: the table's layout, the state size against the budget, the library."""
    from qlmujoco.warehouse import ql_shared
    from qlmujoco.warehouse.planners import LEARNED, LIBRARY_ONLY

    learned = [m for m in args.methods if m in LEARNED and m not in LIBRARY_ONLY]
    given = [o for o in ("ql_table", "ql_block", "ql_memory_mb") if getattr(args, o) is not None]
    if given and not learned:
        ap.error(f"--{given[0].replace('_', '-')}: only with --methods ql_shared, ql_shared_escape or ql_shared_pibt")
    for m in args.methods:
        if m in LIBRARY_ONLY and problem.name != "library":
            ap.error(f"--methods {m}: eq. 3.1's table serves the library only (--problem library), not {problem.name}")
    args.ql_block = ql_shared.BLOCK_SIZE if args.ql_block is None else args.ql_block
    args.ql_memory_mb = ql_shared.DEFAULT_MEMORY_MB if args.ql_memory_mb is None else args.ql_memory_mb
    if not learned:
        return
    graph = problem.graph()
    if args.ql_table is not None:
        fleet = [m for m in learned if m.startswith("ql_fleet")]
        if fleet:  # its table stores the neighbour part: a saved ql_shared table is not one
            ap.error(f"--ql-table: only with ql_shared, ql_shared_escape or ql_shared_pibt, not --methods {fleet[0]} "
                     f"(it trains and caches its own table with the neighbour part)")
        try:
            meta = ql_shared.check_table_for(args.ql_table, graph)
        except ql_shared.TableError as exc:
            ap.error(f"--ql-table {exc}")
        args.ql_block = meta["config"]["block_size"]
    need = ql_shared.memory_bytes(graph, args.ql_block) / 1e6
    if any(m.startswith("ql_fleet") for m in learned):
        need *= ql_shared.N_BITS  # the neighbour part stored (qlmujoco.warehouse.ql_fleet)
    if need > args.ql_memory_mb:
        ap.error(f"--ql-memory-mb {args.ql_memory_mb:g}: {problem.name} with --ql-block {args.ql_block} has "
                 f"{ql_shared.count_states(graph, args.ql_block)} states, {need:.0f} MB while training (allowed: up to "
                 f"the budget; raise it or the block size)")


# ----------------------------------------------------------------------------------------------
# Runs


def _code_hash() -> str:
    root = FilePath(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in sorted((root / "warehouse").glob("*.py")) + sorted((root / "mapf").glob("*.py")) + [FilePath(__file__)]:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def run_tasks(args) -> list[dict]:
    """One task per (method, robots, seed), the largest fleets first (the pool then ends evenly)."""
    from qlmujoco.warehouse.planners import LEARNED

    seeds = range(args.first_seed, args.first_seed + args.seeds)
    lifts = None if args.lift_times is None else args.lift_times.to_dict()
    tasks = [{"problem": args.problem, "method": m, "robots": n, "seed": s, "steps": args.steps,
              "time_limit_s": args.time_limit, "action_model": args.model, "lift_times": lifts}
             for m in args.methods for n in args.robots for s in seeds]
    for t in tasks:
        if t["method"] in LEARNED:
            t.update(ql_block=args.ql_block, ql_table=None if args.ql_table is None else str(args.ql_table))
    return sorted(tasks, key=lambda t: -t["robots"])


def planner_options(task: dict, problem) -> dict:
    """Constructor options of a learned method's planner (`qlmujoco.warehouse.planners.LEARNED`)."""
    from qlmujoco.warehouse.planners import LEARNED, LIBRARY_ONLY
    from qlmujoco.warehouse.ql_shared import QLConfig

    if task["method"] not in LEARNED or task["method"] in LIBRARY_ONLY:
        return {}
    return {"table": task.get("ql_table"), "config": QLConfig(block_size=task["ql_block"]), "follow": problem.follow}


def train_tables(args, say) -> None:
    """The training cache: every learned method's table of each seed, trained once here, before the
    runs (results/ql_shared/, results/ql_eq31/: keyed by the layout's digest and the seed), so that
    workers only load them."""
    from qlmujoco.warehouse.planners import LEARNED, make_planner

    problem = args.problem_obj
    graph = problem.graph()
    for m in dict.fromkeys(m for m in args.methods if m in LEARNED):
        if (m in ("ql_shared_escape", "ql_shared_pibt") and "ql_shared" in args.methods
                or m == "ql_eq31_bits0" and "ql_eq31" in args.methods or m == "ql_fleet_escape" and "ql_fleet" in args.methods):
            continue  # the same table
        for s in range(args.first_seed, args.first_seed + args.seeds):
            planner = make_planner(m, **planner_options({"method": m, "ql_block": args.ql_block, "ql_table": None if
                                                          args.ql_table is None else str(args.ql_table)}, problem))
            t0 = time.perf_counter()
            planner.reset(graph, args.model, 1, s)
            rec = planner.training_record()
            say(f"{m} table, seed {s}: {rec['n_states']} states, {rec['table_bytes'] / 1e6:.1f} MB, trained in "
                f"{rec['training_seconds']:.1f} s ({rec['training_episodes']} episodes); ready in "
                f"{time.perf_counter() - t0:.1f} s")


def task_key(task: dict, code: str) -> str:
    return hashlib.sha256(json.dumps([code, task], sort_keys=True).encode()).hexdigest()[:24]


_WARM: set = set()


def _warm_up(problem, method: str, model: str, options: dict, seed: int) -> None:
    """Compile or load the kernels a run uses, once per process and method, so timings leave it out."""
    from qlmujoco.warehouse.lifelong import run_lifelong
    from qlmujoco.warehouse.planners import make_planner

    if (problem.name, method, model) in _WARM:
        return
    run_lifelong(problem, make_planner(method, **options), robots=min(2, problem.starts.shape[0]), steps=3,
                 seed=seed, time_limit_s=1e9, action_model=model)
    _WARM.add((problem.name, method, model))


def measure_run(task: dict) -> dict:
    """One lifelong run: its record (`RECORD_FIELDS` and more). Runs in a worker."""
    from qlmujoco.fleet.lifts import LiftTimes
    from qlmujoco.warehouse.lifelong import run_lifelong
    from qlmujoco.warehouse.planners import make_planner
    from qlmujoco.warehouse.problems import load_problem

    problem = load_problem(task["problem"])
    lifts = None if task.get("lift_times") is None else LiftTimes(**task["lift_times"])
    options = planner_options(task, problem)
    _warm_up(problem, task["method"], task["action_model"], options, task["seed"])
    t0 = time.perf_counter()
    planner = make_planner(task["method"], **options)
    result = run_lifelong(problem, planner, robots=task["robots"], steps=task["steps"],
                          seed=task["seed"], time_limit_s=task["time_limit_s"], action_model=task["action_model"],
                          lifts=lifts)
    rec = result.record()
    if hasattr(planner, "training_record"):
        rec.update(planner.training_record())
    rec.update(problem=problem.name, wall_s=time.perf_counter() - t0, bound_rule=result.bound_rule,
               timeouts=result.timeouts, ended_early=result.ended_early, visits=result.visits.tolist(),
               height=problem.height, width=problem.width)
    return rec


# ----------------------------------------------------------------------------------------------
# Aggregates


def mean_interval(values) -> dict:
    """Mean and 95 % Student-t interval over seeds (`qlmujoco.intervals.t_interval`; the interval
    is the mean alone for one value)."""
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return {"mean": None, "low": None, "high": None, "n": 0}
    m = float(v.mean())
    if v.size == 1:
        return {"mean": m, "low": m, "high": m, "n": 1}
    low, high = t_interval(v)
    return {"mean": m, "low": low, "high": high, "n": int(v.size)}


def wilson(successes: int, n: int) -> dict:
    """The share ``successes / n`` with its 95 % Wilson score interval (`qlmujoco.intervals.wilson_interval`)."""
    if n == 0:
        return {"rate": None, "low": None, "high": None, "n": 0}
    low, high = wilson_interval(successes, n)
    return {"rate": successes / n, "low": low, "high": high, "n": n}


def aggregate(records: list[dict]) -> list[dict]:
    """One row per (problem, action model, method, robots): the seeds' intervals (module docstring)."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["problem"], r["action_model"], r["method"], r["robots"]), []).append(r)
    out = []
    for (problem, model, method, robots), rs in sorted(groups.items()):
        valid = [r for r in rs if r["valid"]]
        out.append({"problem": problem, "action_model": model, "method": method, "robots": robots,
                    "seeds": sorted(r["seed"] for r in rs), "valid": wilson(len(valid), len(rs)),
                    "throughput_all_runs": mean_interval([r["throughput"] if r["valid"] else 0.0 for r in rs]),
                    "throughput_valid_runs": mean_interval([r["throughput"] for r in valid]),
                    "upper_bound_throughput": mean_interval([r["upper_bound"] / r["steps"] for r in rs]),
                    "plan_ms_median": mean_interval([r["plan_ms_median"] for r in rs]),
                    "plan_ms_p99": mean_interval([r["plan_ms_p99"] for r in rs]),
                    "waits_per_task": mean_interval([r["waits_per_task"] for r in valid]),
                    "timeouts": sum(r["timeouts"] for r in rs), "livelocks": sum(r["livelocks"] for r in rs)})
        if "lift_rides" in rs[0]:
            out[-1].update(lift_rides=mean_interval([r["lift_rides"] for r in rs]),
                           lift_ride_steps_mean=mean_interval([r["lift_ride_steps_mean"] for r in rs]),
                           lift_queue_share=mean_interval([r["lift_queue_steps"] / (r["robots"] * r["steps"]) for r in rs]),
                           lift_stops=mean_interval([r["lift_stops"] for r in rs]))
        if "training_seconds" in rs[0]:
            out[-1].update(stalls=mean_interval([r.get("stalls") for r in rs]),
                           handoff_share=mean_interval([r.get("handoff_steps", 0) / r["steps"] for r in rs]),
                           training_seconds=mean_interval([r["training_seconds"] for r in rs]),
                           table_bytes=rs[0]["table_bytes"], n_states=rs[0]["n_states"], n_free=rs[0].get("n_free"))
    return out


def format_learned(aggregates: list[dict], baseline: str = "pibt") -> str:
    """The learned methods against ``baseline`` at each fleet size: throughput ratio, stalls, training."""
    def f(x, d=2):
        return "-" if x is None else f"{x:.{d}f}"

    base = {(a["problem"], a["robots"]): a["throughput_all_runs"]["mean"] for a in aggregates if a["method"] == baseline}
    lines = [f"| method | robots | throughput (95 % CI) | / {baseline} | / bound | stalls per run | livelocks | "
             "PIBT steps | training s | states | table MB | free cells |", "|" + " --- |" * 12]
    for a in aggregates:
        if "training_seconds" not in a:
            continue
        t, b = a["throughput_all_runs"], a["upper_bound_throughput"]["mean"]
        p = base.get((a["problem"], a["robots"]))
        lines.append(f"| {a['method']} | {a['robots']} | {f(t['mean'], 3)} ({f(t['low'], 3)}-{f(t['high'], 3)}) | "
                     f"{f(t['mean'] / p if p else None)} | {f(t['mean'] / b if b else None)} | "
                     f"{f(a['stalls']['mean'], 0)} | {a['livelocks']} | {f(a['handoff_share']['mean'])} | "
                     f"{f(a['training_seconds']['mean'], 1)} | "
                     f"{a['n_states']} | {a['table_bytes'] / 1e6:.2f} | {a['n_free']} |")
    return "\n".join(lines)


def format_lifts(aggregates: list[dict]) -> str:
    """The lift counts per method and fleet size (``--lifts resource``)."""
    lines = ["| method | robots | rides per run | steps per ride | share of robot-steps queued | moves stopped per run |",
             "|" + " --- |" * 6]
    for a in aggregates:
        if "lift_rides" in a:
            ride = a["lift_ride_steps_mean"]["mean"]
            lines.append(f"| {a['method']} | {a['robots']} | {a['lift_rides']['mean']:.1f} | "
                         f"{'-' if ride is None else f'{ride:.2f}'} | {a['lift_queue_share']['mean']:.3f} | "
                         f"{a['lift_stops']['mean']:.1f} |")
    return "\n".join(lines)


def saturation(aggregates: list[dict]) -> list[dict]:
    """Per method: the fleet size of the highest throughput, and where adding robots stops paying
    (`SATURATION_GAIN`), with the share of the upper bound reached there."""
    out = []
    for method in dict.fromkeys(a["method"] for a in aggregates):
        rows = sorted((a for a in aggregates if a["method"] == method), key=lambda a: a["robots"])
        tp = [a["throughput_all_runs"]["mean"] or 0.0 for a in rows]
        best = int(np.argmax(tp))
        sat = next((i for i in range(len(rows) - 1) if tp[i + 1] < tp[i] * (1 + SATURATION_GAIN)), None)
        at = rows[sat] if sat is not None else None
        out.append({"method": method, "peak_robots": rows[best]["robots"], "peak_throughput": tp[best],
                    "saturates_at": None if at is None else at["robots"],
                    "throughput_there": None if at is None else tp[sat],
                    "bound_share_there": None if at is None else tp[sat] / at["upper_bound_throughput"]["mean"]
                    if at["upper_bound_throughput"]["mean"] else None})
    return out


# ----------------------------------------------------------------------------------------------
# Figures


def plot_throughput(path: FilePath, aggregates: list[dict], title: str) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    bound_drawn = False
    for method in dict.fromkeys(a["method"] for a in aggregates):
        rows = sorted((a for a in aggregates if a["method"] == method), key=lambda a: a["robots"])
        x = [a["robots"] for a in rows]
        m = np.array([a["throughput_all_runs"]["mean"] for a in rows], dtype=float)
        lo = np.array([a["throughput_all_runs"]["low"] for a in rows], dtype=float)
        hi = np.array([a["throughput_all_runs"]["high"] for a in rows], dtype=float)
        ax.errorbar(x, m, yerr=[m - lo, hi - m], marker="o", ms=4, capsize=3, label=f"{method} (all runs, 95 % CI)")
        if not bound_drawn:
            ax.plot(x, [a["upper_bound_throughput"]["mean"] for a in rows], "k--", lw=1,
                    label="upper bound (each robot alone)")
            bound_drawn = True
    ax.set_xscale("log")
    ax.set_xlabel("robots")
    ax.set_ylabel("tasks finished per step")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_plan_time(path: FilePath, aggregates: list[dict], limit_ms: float) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    for method in dict.fromkeys(a["method"] for a in aggregates):
        rows = sorted((a for a in aggregates if a["method"] == method), key=lambda a: a["robots"])
        x = [a["robots"] for a in rows]
        ax.loglog(x, [a["plan_ms_median"]["mean"] for a in rows], "o-", ms=4, label=f"{method} median")
        ax.loglog(x, [a["plan_ms_p99"]["mean"] for a in rows], "^:", ms=4, label=f"{method} 99th percentile")
    ax.axhline(limit_ms, color="r", lw=1, ls="--", label=f"time limit {limit_ms:g} ms")
    ax.set_xlabel("robots")
    ax.set_ylabel("planning time per step (ms)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_congestion(path: FilePath, record: dict) -> None:
    plt = pyplot()
    h, w = record["height"], record["width"]
    visits = np.array(record["visits"], dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=110)
    if h:
        grid = np.ma.masked_equal(visits.reshape(h, w), 0) / record["steps"]
        im = ax.imshow(grid, cmap="magma_r", interpolation="nearest")
    else:
        im = ax.imshow((visits / record["steps"])[None, :], aspect="auto", cmap="magma_r")
    fig.colorbar(im, ax=ax, label="robots per step on the cell")
    ax.set_title(f"{record['problem']}: {record['method']}, {record['robots']} robots, seed {record['seed']}", fontsize=9)
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------


def format_table(aggregates: list[dict]) -> str:
    def f(x, d=3):
        return "-" if x is None else f"{x:.{d}f}"

    lines = ["| method | robots | throughput (all runs, 95 % CI) | upper bound | share of bound | valid | plan ms median | "
             "plan ms p99 | waits/task | timeouts | livelocks |", "|" + " --- |" * 11]
    for a in aggregates:
        t, b = a["throughput_all_runs"], a["upper_bound_throughput"]["mean"]
        lines.append(f"| {a['method']} | {a['robots']} | {f(t['mean'])} ({f(t['low'])}-{f(t['high'])}) | {f(b)} | "
                     f"{f(t['mean'] / b if b and t['mean'] is not None else None, 2)} | "
                     f"{a['valid']['n'] and round(a['valid']['rate'] * a['valid']['n'])}/{a['valid']['n']} | "
                     f"{f(a['plan_ms_median']['mean'], 1)} | {f(a['plan_ms_p99']['mean'], 1)} | "
                     f"{f(a['waits_per_task']['mean'], 2)} | {a['timeouts']} | {a['livelocks']} |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    """The study; exits 130 on Ctrl-C, keeping the finished runs for --resume."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    with study_run(args, ["runs.jsonl"]) as files:
        return run_study(args, files, t_start)


def run_study(args, files, t_start: float) -> dict:
    from qlmujoco import __version__
    from qlmujoco.cli import say
    from qlmujoco.report import write_json
    from qlmujoco.store import compute, keep_only

    from .grid_sim import TqdmProgress

    out: FilePath = args.out
    load_start = load_average()
    tasks = run_tasks(args)
    code = _code_hash()
    keys = [task_key(t, code) for t in tasks]
    problem = args.problem_obj
    lift_text = "" if args.lift_times is None else f", lifts as resources {args.lift_times.to_dict()}"
    say(f"{len(tasks)} runs on {problem.describe()}, {args.model} moves{lift_text}, {args.steps} steps, on {args.backend} "
        f"with {args.jobs or os.cpu_count()} workers")
    train_tables(args, say)
    records = compute(keys, tasks, measure_run, out / "runs.jsonl", resume=args.resume, required=RECORD_FIELDS,
                      backend=args.backend, jobs=args.jobs, address=args.address,
                      progress=TqdmProgress("warehouse study", "runs"), what="runs")
    keep_only(out / "runs.jsonl", keys)
    files.add(out / "runs.jsonl")
    records = sorted(records, key=lambda r: (args.methods.index(r["method"]), r["robots"], r["seed"]))
    aggregates = aggregate(records)
    meta = {"study": STUDY, "problem": problem.name, "problem_source": problem.source, "format": problem.format,
            "assignment": problem.assignment, "reveal": problem.reveal, "action_model": args.model,
            "methods": list(args.methods), "robots": list(args.robots), "steps": args.steps, "seeds": args.seeds,
            "first_seed": args.first_seed, "time_limit_s": args.time_limit, "quick": args.quick, "lifts": args.lifts,
            "lift_times": None if args.lift_times is None else args.lift_times.to_dict(),
            "bound_rule": records[0]["bound_rule"] if records else None, "saturation_gain": SATURATION_GAIN,
            "backend": args.backend, "jobs": args.jobs or os.cpu_count(), "resumed": args.resume,
            "qlmujoco": __version__, "cpu_count": os.cpu_count(), "load_average_start": load_start,
            "timing": "planning time per step in a worker process; workers share the machine's cores (jobs, load)"}
    slim = [{k: v for k, v in r.items() if k != "visits"} for r in records]
    summary = {"meta": meta, "records": slim, "aggregates": aggregates, "saturation": saturation(aggregates)}
    sim_error = ""
    if args.simulate:  # the MuJoCo window (qlmujoco.studies.warehouse_sim)
        summary["sim_records"], sim_error = run_simulations(args, files)
    biggest = max(records, key=lambda r: (r["method"] == args.methods[0], r["robots"], -r["seed"]))
    title = f"{problem.name} ({problem.assignment}, {args.model}), {args.steps} steps, seeds {args.seeds}"
    failed = draw_figures(out, files, (("throughput.png", lambda p: plot_throughput(p, aggregates, title)),
                                       ("plan_time.png", lambda p: plot_plan_time(p, aggregates, 1e3 * args.time_limit)),
                                       ("congestion.png", lambda p: plot_congestion(p, biggest))), say)
    meta["run_time_s"] = time.perf_counter() - t_start
    meta["load_average_end"] = load_average()
    files.add(write_json(out / "summary.json", summary))
    files.finish()
    print("\n" + format_table(aggregates))
    if any("training_seconds" in a for a in aggregates):
        print("\n" + format_learned(aggregates))
    if any("lift_rides" in a for a in aggregates):
        print("\nLifts (" + ", ".join(f"{k} {v:g}" for k, v in args.lift_times.to_dict().items()) + "):\n"
              + format_lifts(aggregates))
    if summary.get("sim_records"):
        print("\nMuJoCo window:\n" + format_sim_table(summary["sim_records"]))
    print(f"\n{len(records)} runs; total time {meta['run_time_s']:.0f} s (load average {load_start} at the start, "
          f"{meta['load_average_end']} at the end). Results in {out}/")
    if failed:
        raise SystemExit(f"error: {' and '.join(failed)} failed (above); every other output is in {out}/")
    if sim_error:
        raise SystemExit(f"error: {sim_error} (above); every other output is in {out}/")
    return summary


if __name__ == "__main__":
    main()
