"""Diagonal moves against the orthogonal model (issue 25; dissertation section 4.2), on grid and in MuJoCo.

    python -m experiments.diagonal_study [--maps lars_map1 lars_map2 cba_library] [--warehouses 0 1]
        [--penalties 0 1 2 5 20] [--starts 8|all] [--seeds 3] [--jobs N] [--out results/diagonal_study]

For every map (the shipped ones by name, and seeded warehouses `layouts.warehouse_layout`
``--warehouse-size`` with ``--warehouse-targets``, one per ``--warehouses`` seed), with the map's own
reward and schedule (cba_library: cba2022, the others lars2023; as `grid_study`):

1. **Training** (`train.csv`): the state count of each model and, for ``--seeds`` seeds, the
   Q-learning wall time of the map's schedule (kernel compilation excluded) and the episodes until
   every start state's greedy rollout succeeds (Algorithm 2's exploring starts with a check every
   5,000 episodes, stopping at the first check that finds none left, capped at ``--converge-cap``).
   The 8-move model is trained at every penalty of ``--penalties`` (seed ``--first-seed`` only past
   penalty 0).
2. **Grid** (`plans.csv`): from every free cell and the four orthogonal headings (the same poses for
   both models), the exact optimum, Q-learning (every seed's table) and the greedy Dijkstra, A* and
   BFS baselines: length (a diagonal sqrt(2) cells), turns (90-degree units), cost, the diagonals
   and the diagonals next to an obstacle (`qlmujoco.diagonal`).
3. **MuJoCo** (`sim.csv`): a seeded sample of ``--starts`` of those poses (the same for both models;
   ``all`` for every one), the optimum and QL (first seed) of each model and penalty and the
   greedy Dijkstra of each model, driven by the Pioneer 3-DX with ``--controller`` and the run not
   stopped at a contact (``stop_on_collision=False``: `simulate.simulate`), so that every
   robot-shelf contact event is counted: time, battery energy, tracking error and contacts.
   ``--clearance`` sets how far the shelves stop short of their cells (`scene.build_scene`).

`summary.json` holds every aggregate; the tables are printed as Markdown. Bad options are one line,
exit 2, before any work. Identical paths are driven once.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import replace
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import OneLineParser, count, describe_load, finite, machine, markdown_table
from qlmujoco.cli import OutputError, RunFiles, interruptible, phase, refuse, say, warm_up_kernels

DEFAULT_MAPS = ("lars_map1", "lars_map2", "cba_library")
DEFAULT_PENALTIES = (0.0, 1.0, 2.0, 5.0, 20.0)
SCHEDULE_OF = {"cba_library": "cba2022"}
"""The map's own schedule and rewards in the dissertation; lars2023 for any other (as grid_study)."""


def parse_args(argv=None):
    ap = OneLineParser(prog=commands.prog("diagonal_study"), description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="*", default=list(DEFAULT_MAPS), help="shipped map names or map files")
    ap.add_argument("--warehouses", type=count("--warehouses", 0), nargs="*", default=[0, 1], metavar="SEED",
                    help="seeds of the warehouse layouts (default 0 1; none: --warehouses with no value)")
    ap.add_argument("--warehouse-size", type=count("--warehouse-size", 3), nargs=2, default=[12, 18],
                    metavar=("ROWS", "COLS"), help="warehouse size in cells (default 12 18)")
    ap.add_argument("--warehouse-targets", type=count("--warehouse-targets"), default=4, help="targets (default 4)")
    ap.add_argument("--penalties", type=finite("--penalties", 0, low_open=False), nargs="+",
                    default=list(DEFAULT_PENALTIES), metavar="W",
                    help="diagonal penalties swept, each finite and >= 0 (default 0 1 2 5 20; 0 is always run)")
    ap.add_argument("--seeds", type=count("--seeds"), default=3, help="Q-tables per model at penalty 0 (default 3)")
    ap.add_argument("--first-seed", type=count("--first-seed", 0), default=0, help="seed of the first table")
    ap.add_argument("--converge-cap", type=count("--converge-cap"), default=200_000,
                    help="episode cap of the convergence runs (default 200000)")
    ap.add_argument("--starts", type=count("--starts", allow_all=True), default=8,
                    help="start poses driven in MuJoCo per map, a seeded sample, or 'all' (default 8)")
    ap.add_argument("--sim-seed", type=count("--sim-seed", 0), default=0, help="seed of that sample (default 0)")
    ap.add_argument("--controller", choices=("vector_field", "waypoint"), default="vector_field",
                    help="path follower (default vector_field)")
    ap.add_argument("--clearance", type=finite("--clearance", 0, 0.2, low_open=False), default=None,
                    help="m the shelves stop short of their cells (default: the scene's, 0.08)")
    ap.add_argument("--no-sim", action="store_true", help="grid and training only")
    ap.add_argument("--jobs", type=count("--jobs"), default=None, help="worker processes (default: every core)")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "diagonal_study", help="output folder")
    args = ap.parse_args(argv)
    args.penalties = sorted(set([0.0] + args.penalties))
    try:
        args.grid_maps = study_maps(args)
    except ValueError as exc:  # MapError included
        ap.error(f"--maps: {exc}")
    return args


def study_maps(args) -> list:
    """The maps of the study, each checked against the memory budget of its 8-move MDP."""
    from qlmujoco import load_map
    from qlmujoco.layouts import warehouse_layout
    from qlmujoco.mdp import check_mdp_size

    maps = [load_map(n) for n in args.maps]
    rows, cols = args.warehouse_size
    maps += [warehouse_layout(rows, cols, args.warehouse_targets, s) for s in args.warehouses]
    for m in maps:
        check_mdp_size(m, moves=8)
    return maps


def model_weights(grid_map, penalty: float):
    from qlmujoco.mdp import RewardWeights

    w = RewardWeights.preset(SCHEDULE_OF.get(grid_map.name, "lars2023"))
    return replace(w, diagonal=-penalty) if penalty else w


def models(args) -> list[tuple[int, float]]:
    """(moves, penalty) of every model: the orthogonal one, then 8 moves at each penalty."""
    return [(4, 0.0)] + [(8, w) for w in args.penalties]


# ----------------------------------------------------------------------------------------------
# 1. Training


def train_model(mdp, schedule: str, seeds: list[int], cap: int) -> tuple[list, list[dict]]:
    """Tables of the map's schedule (one per seed) and one training row per seed."""
    from qlmujoco.qlearning import QLearningConfig, train

    config = QLearningConfig.preset(schedule)
    converge = QLearningConfig.preset("lars2023", episodes=cap, stop_when_converged=True)
    tables, rows = [], []
    for seed in seeds:
        t0 = time.perf_counter()
        result = train(mdp, config, seed=seed)
        seconds = time.perf_counter() - t0
        t0 = time.perf_counter()
        conv = train(mdp, converge, seed=seed)
        conv_s = time.perf_counter() - t0
        tables.append(result)
        rows.append({"seed": seed, "n_states": mdp.n_states, "state_actions": mdp.n_states * 3,
                     "schedule": schedule, "episodes": config.episodes, "train_s": seconds,
                     "train_steps": int(result.lengths.sum()), "not_converged_end": _not_converged(mdp, result.q),
                     "converged_at_episodes": conv.converged_at if conv.converged_at is not None else math.nan,
                     "converge_s": conv_s})
    return tables, rows


def _not_converged(mdp, q) -> int:
    from qlmujoco.qlearning import not_converged, training_starts

    return int(not_converged(mdp, q, training_starts(mdp), 200).shape[0])


# ----------------------------------------------------------------------------------------------
# 2. Grid


def start_poses(grid_map, moves: int) -> list:
    """Every free cell with the four orthogonal headings (45-degree units in the 8-move model)."""
    from qlmujoco import Pose

    k = 1 if moves == 4 else 2
    return [Pose(r, c, k * h, moves) for r, c in grid_map.free_cells for h in range(4)]


def plan_rows(mdp, tables, penalty: float) -> tuple[list[dict], dict]:
    """One row per (planner, seed, start); and the paths keyed by (planner, start index) (QL: the
    first seed's), for the simulation."""
    from qlmujoco.diagonal import path_diagonals
    from qlmujoco.metrics import path_metrics
    from qlmujoco.planners import plan_ql, planners_for

    grid_map = mdp.grid_map
    starts = start_poses(grid_map, mdp.moves)
    plans = planners_for(mdp)
    jobs = [("optimal", None, plans["optimal"])]
    if penalty == 0:  # the baselines ignore the penalty: planned once per model
        jobs += [(n, None, plans[n]) for n in ("dijkstra", "astar", "bfs")]
    jobs += [("ql", t.seed, lambda s, q=t.q: plan_ql(mdp, q, s)) for t in tables]
    rows, paths = [], {}
    for name, seed, plan in jobs:
        for i, start in enumerate(starts):
            path = plan(start)
            m = path_metrics(path, grid_map.cell_size, mdp.weights, grid_map.obstacles)
            diag, near = path_diagonals(path, grid_map.obstacles) if mdp.moves == 8 else (0, 0)
            rows.append({"map": grid_map.name, "moves": mdp.moves, "penalty": penalty, "planner": name,
                         "seed": "" if seed is None else seed, "row": start.row, "col": start.col,
                         "heading": start.heading, "success": path.success, "length_m": m.length_m,
                         "turns": m.turns, "turn_actions": m.turn_actions, "cost": m.cost,
                         "diagonals": diag, "near_diagonals": near})
            if seed is None or seed == tables[0].seed:
                paths[(name, i)] = path
    return rows, paths


# ----------------------------------------------------------------------------------------------
# 3. MuJoCo

_SCENES: dict = {}


def drive(task) -> dict:
    """One MuJoCo run of ``(grid_map, path, controller, clearance)`` that goes on through contacts."""
    from qlmujoco.batch import CONTROLLERS
    from qlmujoco.scene import compile_scene
    from qlmujoco.simulate import simulate

    grid_map, path, controller, clearance = task
    if not path.success:
        return {"sim_ok": False, "failure": f"plan failed: {path.failure}"}
    key = (grid_map.content_hash, clearance)
    if key not in _SCENES:
        _SCENES[key] = compile_scene(grid_map, **({} if clearance is None else {"clearance": clearance}))
    try:
        res = simulate(grid_map, path, CONTROLLERS[controller](), model=_SCENES[key], stop_on_collision=False)
    except Exception as exc:  # noqa: BLE001 - a crashed run is recorded, the others go on
        return {"sim_ok": False, "failure": f"crash: {type(exc).__name__}: {exc}"}
    return {"sim_ok": bool(res.success), "failure": res.failure or "", "time_s": res.time,
            "distance_m": res.distance, "battery_energy_j": res.battery_energy,
            "tracking_rms_m": res.tracking_rms, "tracking_max_m": res.tracking_max, "contacts": int(res.contacts)}


def sample_indices(n: int, k, seed: int) -> list[int]:
    if k == "all" or k >= n:
        return list(range(n))
    return sorted(np.random.default_rng(seed).choice(n, size=k, replace=False).tolist())


def simulate_all(jobs_in: list[tuple[dict, object, object]], args) -> list[dict]:
    """Drive every (row head, grid_map, path) once per distinct path; rows in input order."""
    from qlmujoco.store import pool_map

    distinct, index = [], {}
    for head, grid_map, path in jobs_in:
        k = (grid_map.content_hash, path.start.row, path.start.col, path.start.heading, path.start.n_headings,
             np.asarray(path.actions, dtype=np.int8).tobytes())
        if k not in index:
            index[k] = len(distinct)
            distinct.append((grid_map, path, args.controller, args.clearance))
        head["_task"] = index[k]
    say(f"driving {len(distinct)} distinct paths in MuJoCo ({len(jobs_in)} runs)")
    out = [None] * len(distinct)
    t0 = time.perf_counter()
    for n, (i, rec) in enumerate(pool_map(drive, distinct, args.jobs), 1):
        out[i] = rec
        if n % 20 == 0 or n == len(distinct):
            say(f"  {n}/{len(distinct)} driven ({time.perf_counter() - t0:.0f} s, {describe_load()})")
    return [{k: v for k, v in head.items() if k != "_task"} | out[head["_task"]] for head, _, _ in jobs_in]


# ----------------------------------------------------------------------------------------------
# Aggregates and tables


def _mean(values) -> float:
    a = np.asarray([v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))], dtype=float)
    return float(a.mean()) if a.size else math.nan


def summarize(train_rows, plan_rows_, sim_rows) -> dict:
    groups: dict = {}
    for r in train_rows:
        groups.setdefault(("train", r["map"], r["moves"], r["penalty"]), []).append(r)
    for r in plan_rows_:
        groups.setdefault(("plan", r["map"], r["moves"], r["penalty"], r["planner"]), []).append(r)
    for r in sim_rows:
        groups.setdefault(("sim", r["map"], r["moves"], r["penalty"], r["planner"]), []).append(r)
    out = {"train": [], "plan": [], "sim": []}
    for key, rows in groups.items():
        kind, rec = key[0], dict(zip(("map", "moves", "penalty", "planner"), key[1:]))
        if kind == "train":
            rec |= {"n_states": rows[0]["n_states"], "seeds": len(rows), "train_s": _mean(r["train_s"] for r in rows),
                    "train_steps": _mean(r["train_steps"] for r in rows),
                    "not_converged_end": _mean(r["not_converged_end"] for r in rows),
                    "converged_runs": sum(1 for r in rows if not math.isnan(r["converged_at_episodes"])),
                    "converged_at_episodes": _mean(r["converged_at_episodes"] for r in rows),
                    "converge_s": _mean(r["converge_s"] for r in rows)}
        elif kind == "plan":
            ok = [r for r in rows if r["success"]]
            rec |= {"paths": len(rows), "success_rate": len(ok) / len(rows),
                    **{f: _mean(r[f] for r in ok) for f in ("length_m", "turns", "cost", "diagonals", "near_diagonals")}}
        else:
            ok = [r for r in rows if r["sim_ok"]]
            rec |= {"runs": len(rows), "runs_ok": len(ok), "runs_with_contact": sum(1 for r in rows if r.get("contacts", 0)),
                    "contacts": sum(r.get("contacts", 0) for r in rows),
                    **{f: _mean(r[f] for r in ok) for f in ("length_m", "turns", "time_s", "battery_energy_j",
                                                             "tracking_rms_m", "tracking_max_m")}}
        out[kind].append(rec)
    return out


def _f(v, digits=2) -> str:
    return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def format_tables(summary: dict) -> str:
    t = markdown_table(
        ["Map", "Moves", "W", "States", "Train s (schedule)", "Not converged at end", "Episodes to converge",
         "Converge s"],
        [[r["map"], r["moves"], f"{r['penalty']:g}", f"{r['n_states']:,}", _f(r["train_s"], 2),
          _f(r["not_converged_end"], 1),
          f"{_f(r['converged_at_episodes'], 0)} ({r['converged_runs']}/{r['seeds']})", _f(r["converge_s"], 2)]
         for r in summary["train"]])
    p = markdown_table(
        ["Map", "Moves", "W", "Planner", "Success %", "Length m", "Turns", "Cost", "Diagonals", "Near obstacle"],
        [[r["map"], r["moves"], f"{r['penalty']:g}", r["planner"], _f(100 * r["success_rate"], 1), _f(r["length_m"]),
          _f(r["turns"]), _f(r["cost"]), _f(r["diagonals"]), _f(r["near_diagonals"])] for r in summary["plan"]])
    s = markdown_table(
        ["Map", "Moves", "W", "Planner", "Runs ok", "Length m", "Turns", "Time s", "Battery J", "Tracking RMS cm",
         "Tracking max cm", "Runs with contact", "Contacts"],
        [[r["map"], r["moves"], f"{r['penalty']:g}", r["planner"], f"{r['runs_ok']}/{r['runs']}", _f(r["length_m"]),
          _f(r["turns"]), _f(r["time_s"], 1), _f(r["battery_energy_j"], 0), _f(100 * r["tracking_rms_m"]),
          _f(100 * r["tracking_max_m"]), r["runs_with_contact"], r["contacts"]] for r in summary["sim"]])
    return f"Training\n\n{t}\n\nGrid, every start\n\n{p}\n\nMuJoCo\n\n{s}\n"


# ----------------------------------------------------------------------------------------------


def warm_up_eight_move_kernels() -> float:
    """Compile the 8-move kernels (the cost-table optimum, the 8-connected searches) once."""
    from qlmujoco import Pose, parse_map
    from qlmujoco.exact import optimal_costs
    from qlmujoco.mdp import build_mdp
    from qlmujoco.planners import planners_for

    t0 = time.perf_counter()
    mdp = build_mdp(parse_map("...\n.#1\n", name="warm_up8"), "lars2023", moves=8)
    optimal_costs(mdp)
    for plan in planners_for(mdp).values():
        plan(Pose(0, 0, 0, 8))
    return time.perf_counter() - t0


def run(args, files: RunFiles) -> dict:
    from qlmujoco.mdp import build_mdp
    from qlmujoco.report import write_csv, write_json

    compile_s = warm_up_kernels() + warm_up_eight_move_kernels()
    train_rows, all_plans, sim_jobs = [], [], []
    for grid_map in args.grid_maps:
        schedule = SCHEDULE_OF.get(grid_map.name, "lars2023")
        sample = sample_indices(len(grid_map.free_cells) * 4, args.starts, args.sim_seed)
        for moves, penalty in models(args):
            mdp = build_mdp(grid_map, model_weights(grid_map, penalty), moves=moves)
            n_seeds = args.seeds if penalty == 0 else 1
            seeds = [args.first_seed + i for i in range(n_seeds)]
            with phase(f"{grid_map.name}, {moves} moves, penalty {penalty:g}: {mdp.n_states:,} states, "
                       f"training {n_seeds} table(s) ({schedule}) and planning"):
                tables, rows = train_model(mdp, schedule, seeds, args.converge_cap)
                train_rows += [{"map": grid_map.name, "moves": moves, "penalty": penalty} | r for r in rows]
                rows, paths = plan_rows(mdp, tables, penalty)
                all_plans += rows
            planners = ("optimal", "ql") + (("dijkstra",) if penalty == 0 else ())
            for name in planners:
                for i in sample:
                    path = paths[(name, i)]
                    head = {"map": grid_map.name, "moves": moves, "penalty": penalty, "planner": name,
                            "row": path.start.row, "col": path.start.col, "heading": path.start.heading}
                    sim_jobs.append((head, grid_map, path))
    files.add(write_csv(args.out / "train.csv", train_rows))
    files.add(write_csv(args.out / "plans.csv", all_plans))
    sim_rows = []
    if not args.no_sim:
        sim_rows = simulate_all(sim_jobs, args)
        lookup = {(r["map"], r["moves"], r["penalty"], r["planner"], r["row"], r["col"], r["heading"]): r
                  for r in all_plans if r["seed"] in ("", args.first_seed)}
        for r in sim_rows:
            g = lookup[(r["map"], r["moves"], r["penalty"], r["planner"], r["row"], r["col"], r["heading"])]
            r |= {"length_m": g["length_m"], "turns": g["turns"], "diagonals": g["diagonals"],
                  "near_diagonals": g["near_diagonals"]}
        files.add(write_csv(args.out / "sim.csv", sim_rows))
    summary = summarize(train_rows, all_plans, sim_rows)
    summary["meta"] = {"maps": [m.name for m in args.grid_maps], "map_hashes": {m.name: m.content_hash for m in args.grid_maps},
                       "penalties": args.penalties, "seeds": args.seeds, "first_seed": args.first_seed,
                       "starts": args.starts, "sim_seed": args.sim_seed, "controller": args.controller,
                       "clearance": args.clearance, "converge_cap": args.converge_cap,
                       "kernel_preparation_s": compile_s, "load": describe_load(), "machine": machine(),
                       "command": sys.argv}
    files.add(write_json(args.out / "summary.json", summary))
    return summary


def main(argv=None) -> dict:
    args = parse_args(argv)
    try:
        files = RunFiles.start(args.out)
    except OutputError as exc:
        refuse(str(exc))
    t0 = time.perf_counter()
    with interruptible(files.describe):
        summary = run(args, files)
        files.finish()
    print(format_tables(summary))
    print(f"Total run time {time.perf_counter() - t0:.0f} s ({describe_load()}). Results in {args.out}/")
    return summary


if __name__ == "__main__":
    main()
