"""A grid-level planning study on one map, laid out like the dissertation's Tables 1 to 3.

    python -m experiments.grid_study --map lars_map2 [--schedule lars2023] [--reward lars2023]

Trains one Q-table per seed, evaluates every planner from every free cell and all four headings,
prints the table with the published values beside ours, and writes to the output folder, in
this order (so that a late failure keeps what came before):

* ``tables/seed_NN.npz``: the trained Q-tables with their metadata, each as it is trained.
* ``per_start.csv``: one row per (planner, seed, start pose).
* ``summary.json`` (full precision), ``summary.csv``: one record per planner.
* ``training_curve.png``: mean, standard deviation and range of the episode return over seeds.
* ``paths.png``: every planner's path from one start pose.
* ``manifest.json``: the files this run wrote. A rerun into the same folder first removes the
  files its previous manifest lists (`qlmujoco.cli.RunFiles`), so the folder holds one run.

A figure that fails is reported and the run exits with status 1, the other outputs written.
Ctrl-C exits with status 130 and says what was kept. The map-specific entry points
(``experiments.lars_map1``, ``lars_map2``, ``cba_library``) call `main` with their map, schedule
and rewards.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path as FilePath

import numpy as np
from tqdm import tqdm

from . import commands
from qlmujoco import Pose, build_mdp, load_map
from .grid_sim import SIM_STORE, SIM_SUMMARY_FIELDS, format_sim_table, simulate_sample, summarize_sim
from .common import add_moves_options, check_moves_options, draw_figures, study_weights
from .grid_tours import add_import_options, load_study_map, run_tour_study, tabular_refusal
from qlmujoco.cli import OneLineParser, OutputError, RunFiles, interruptible, phase, refuse, say, warm_up_kernels
from qlmujoco.evaluate import PER_START_FIELDS, all_start_poses, evaluate_planner, optimality_gap, summarize
from qlmujoco.exact import optimal_costs, value_iteration
from qlmujoco.mdp import MAX_TABULAR_TARGETS, check_mdp_size
from qlmujoco.planners import DISPLAY_NAMES, PLANNER_NAMES, plan_ql, planners_for
from qlmujoco.qlearning import SCHEDULES, QLearningConfig, save_table, train
from qlmujoco.store import StoreError
from qlmujoco.report import (PUBLISHED, format_table, plot_paths, plot_training_curve, study_note, write_csv,
                             write_json)

DEFAULT_SIM_STARTS = 100
SUMMARY_FIELDS = (
    "planner", "path_length_m", "path_length_m_sd", "path_length_cells_m", "turns", "turns_sd",
    "turns_after_first_move", "turns_after_first_move_sd", "planning_time_ms", "planning_time_ms_sd",
    "success_rate", "n_paths", "cost", "cost_sd",
) + SIM_SUMMARY_FIELDS
STUDIES = {"lars_map1": ("lars2023", "lars2023"), "lars_map2": ("lars2023", "lars2023"),
           "cba_library": ("cba2022", "cba2022")}
"""The dissertation's schedule and rewards for each shipped map; any other map defaults to lars2023."""


def parse_args(argv, map_name: str | None, schedule: str | None, reward: str | None) -> argparse.Namespace:
    generic = map_name is None
    ap = OneLineParser(
        prog=commands.prog("grid_study" if generic else map_name),
        description=(f"Grid-level planning study on {'a map' if generic else map_name}: Q-learning against "
                     "the greedy Dijkstra, A* and BFS baselines and the exact optimum, laid out like the "
                     "dissertation's Tables 1 to 3."),
    )
    if generic:
        ap.add_argument("--map", required=True,
                        help="map file or shipped map name (lars_map1, lars_map2, cba_library), or a ROS map_server "
                        ".yaml or MovingAI .map file (with --cell-size and --targets)")
        ap.add_argument("--schedule", choices=sorted(SCHEDULES), default=None,
                        help="Q-learning schedule (default: the map's own in the dissertation, else lars2023)")
        ap.add_argument("--reward", choices=sorted(SCHEDULES), default=None,
                        help="reward weights (default: as --schedule)")
    ap.add_argument("--seeds", type=int, default=20, help="number of independently trained Q-tables (default 20)")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first table; table i uses first_seed + i")
    ap.add_argument("--episodes", type=int, default=None, help="override the schedule's episode budget")
    ap.add_argument("--repeats", type=int, default=5, help="planning-time repeats per start pose (median)")
    ap.add_argument("--plot-start", type=int, nargs=3, default=None, metavar=("ROW", "COL", "HEADING"),
                    help="start pose drawn in paths.png (default: 0 0 0 where that cell is free, else the first "
                    "target's cell, heading 0)")
    ap.add_argument("--out", type=FilePath, default=None,
                    help="output folder (default results/<map>); a rerun replaces the previous run's files")
    sim = ap.add_argument_group("physical execution in MuJoCo")
    sim.add_argument("--simulate", action="store_true",
                     help="also drive every planner's paths with the simulated Pioneer 3-DX")
    sim.add_argument("--starts", default=str(DEFAULT_SIM_STARTS),
                     help=f"start poses to simulate, a seeded sample (default {DEFAULT_SIM_STARTS}) or 'all'")
    sim.add_argument("--sim-seed", type=int, default=0, help="seed of the sample of start poses (default 0)")
    sim.add_argument("--controller", choices=["vector_field", "waypoint"], default="vector_field",
                     help="path follower (default vector_field)")
    sim.add_argument("--jobs", type=int, default=None, help="worker processes (default: every core)")
    sim.add_argument("--resume", action="store_true",
                     help=f"keep the simulated runs already in OUT/{SIM_STORE} and drive only the others")
    if generic:
        add_import_options(ap)
    add_moves_options(ap)
    args = ap.parse_args(argv)
    check_moves_options(ap, args)
    if generic:
        try:
            grid_map = args.grid_map = load_study_map(args)
            if grid_map.n_targets <= MAX_TABULAR_TARGETS:  # more: the many-target planners run instead
                check_mdp_size(grid_map)  # over the memory budget: refused before any output
        except ValueError as exc:  # MapError included
            ap.error(f"--map: {exc}")
        default = STUDIES.get(grid_map.name, ("lars2023", "lars2023"))
        args.schedule = args.schedule or default[0]
        args.reward = args.reward or (default[1] if args.schedule == default[0] else args.schedule)
        args.map_name = grid_map.name
    else:
        args.map, args.map_name, args.schedule, args.reward = map_name, map_name, schedule, reward
    args.out = FilePath("results") / args.map_name if args.out is None else args.out
    if args.starts != "all":
        try:
            args.starts = int(args.starts)
        except ValueError:
            ap.error(f"--starts must be a positive integer or 'all', got {args.starts!r}")
        if args.starts < 1:
            ap.error(f"--starts must be a positive integer or 'all', got {args.starts}")
    if args.jobs is not None and args.jobs < 1:
        ap.error(f"--jobs must be at least 1, got {args.jobs}")
    if args.seeds < 1:
        ap.error(f"--seeds must be at least 1, got {args.seeds}")
    if args.repeats < 1:
        ap.error(f"--repeats must be at least 1, got {args.repeats}")
    if args.episodes is not None and args.episodes < 1:
        ap.error(f"--episodes must be at least 1, got {args.episodes}")
    return args


def main(argv=None, map_name: str | None = None, schedule: str = "lars2023", reward: str = "lars2023") -> dict:
    """Run the study; ``map_name`` None reads ``--map`` (and ``--schedule``, ``--reward``) from ``argv``.

    Returns the summary (``{"meta": ..., "planners": [...]}``). Exits with status 2 on a bad
    ``--out`` or ``--plot-start`` (before any work), 1 after writing everything else when a figure
    fails, 130 on Ctrl-C.
    """
    args = parse_args(argv, map_name, schedule, reward)
    grid_map = getattr(args, "grid_map", None) or load_map(args.map)
    if args.plot_start is None:
        plot_start = default_plot_start(grid_map)
    else:
        plot_start = Pose(*args.plot_start)
        if not grid_map.is_free(plot_start.cell) or plot_start.heading not in range(4):
            refuse(f"--plot-start {' '.join(map(str, args.plot_start))}: not a free cell with heading 0..3 on "
                   f"{grid_map.name} (a free cell of its {grid_map.rows} x {grid_map.cols} grid, e.g. "
                   f"{' '.join(map(str, default_plot_start(grid_map).cell))} 0)")
    if args.moves == 8:  # the same physical heading in 45-degree units
        plot_start = Pose(plot_start.row, plot_start.col, 2 * plot_start.heading, 8)
    try:
        # --resume builds on the simulated runs stored by the previous run: they stay, and are this run's.
        files = RunFiles.start(args.out, keep=[SIM_STORE] if args.resume else [])
    except OutputError as exc:
        refuse(str(exc))
    left_out = tabular_refusal(grid_map)
    if left_out and args.moves != 4:
        refuse(f"--moves {args.moves}: {grid_map.name} is planned by the many-target tour planner, which has only the "
               "orthogonal moves (--moves 4)")
    with interruptible(files.describe):
        try:
            if left_out:
                summary, failed = run_tour_study(args, grid_map, plot_start, files, left_out)
            else:
                summary, failed = run_study(args, grid_map, plot_start, files)
        except StoreError as exc:  # the check at completion (store.keep_only) found lost records
            raise SystemExit(f"error: {exc}") from None
        files.finish()
    if failed:
        raise SystemExit(f"error: {' and '.join(failed)} failed (above); every other output is in {args.out}/")
    return summary


def default_plot_start(grid_map) -> Pose:
    """The pose paths.png starts from when ``--plot-start`` is not given: cell (0, 0) heading 0
    where that cell is free (the shipped maps' figures), else the first target's cell (an
    imported map's corner is usually its wall), else the first free cell in row-major order."""
    if grid_map.is_free((0, 0)):
        return Pose(0, 0, 0)
    if grid_map.targets:
        return Pose(*grid_map.targets[0], 0)
    return Pose(*grid_map.free_cells[0], 0)


def train_tables(mdp, config: QLearningConfig, seeds: list[int], out: FilePath, files: RunFiles):
    """Train and save one table per seed; returns (results, training seconds per table), the
    seconds leaving out kernel compilation (`warm_up_kernels` runs first)."""
    tables, train_s = [], []
    with tqdm(total=len(seeds) * config.episodes, desc=f"training {len(seeds)} Q-tables", unit="ep",
              unit_scale=True, file=sys.stderr) as bar:
        for seed in seeds:
            done = [0]

            def progress(n, done=done):
                bar.update(n - done[0])
                done[0] = n

            t0 = time.perf_counter()
            result = train(mdp, config, seed=seed, progress=progress)
            train_s.append(time.perf_counter() - t0)
            files.add(save_table(result, out / "tables" / f"seed_{seed:02d}.npz"))
            tables.append(result)
    return tables, train_s


def evaluate_all(mdp, tables, config: QLearningConfig, starts, repeats: int, timings: dict | None = None) -> list[dict]:
    """Every baseline, the optimum and every Q-table from every start pose: the per-start rows.
    The optimum plans every start from one backward pass (`exact.optimal_costs`), whose seconds go
    to ``timings["optimal_cost_to_go_s"]``."""
    grid_map = mdp.grid_map
    rows = []
    cost_to_go = None
    if mdp.action_cost is None:  # the eight-move MDP's optimum is searched per start (`planners.plan_optimal`)
        with phase(f"the exact optimum's cost-to-go: one backward pass over {mdp.n_states:,} states, for every start"):
            t0 = time.perf_counter()
            cost_to_go = optimal_costs(mdp)
            if timings is not None:
                timings["optimal_cost_to_go_s"] = time.perf_counter() - t0
    planners = planners_for(mdp, cost_to_go=cost_to_go)
    baselines = ("dijkstra", "astar", "bfs", "optimal")
    with tqdm(total=len(baselines) + len(tables), desc=f"evaluating from {len(starts)} start poses",
              unit="planner", file=sys.stderr) as bar:
        for name in baselines:
            bar.set_postfix_str(DISPLAY_NAMES[name])
            rows += evaluate_planner(name, planners[name], starts, grid_map, mdp.weights, repeats)[0]
            bar.update(1)
        for result in tables:
            bar.set_postfix_str(f"QL seed {result.seed}")
            q = result.q
            rows += evaluate_planner("ql", lambda s, q=q: plan_ql(mdp, q, s, config.max_steps), starts, grid_map,
                                     mdp.weights, repeats, seed=result.seed)[0]
            bar.update(1)
    return rows


def summarize_planners(rows: list[dict], map_name: str, cell_size: float) -> list[dict]:
    """One summary record per planner, with the published values where there are any."""
    summary = []
    for name in PLANNER_NAMES:
        rec = summarize(rows, name)
        rec["path_length_m"] = rec.pop("length_m")
        rec["path_length_m_sd"] = rec.pop("length_m_sd")
        # Counted like the published baseline rows: the cells of the path, the start included.
        rec["path_length_cells_m"] = rec["path_length_m"] + cell_size
        if name != "optimal":
            rec.update(optimality_gap(rows, name))
        if name in PUBLISHED.get(map_name, {}):
            rec["published"] = PUBLISHED[map_name][name]
        summary.append(rec)
    return summary


def grid_figures(out: FilePath, files: RunFiles, grid_map, mdp, tables, config, plot_start: Pose, title: str) -> list[str]:
    """training_curve.png and paths.png; returns the names of the figures that failed (each
    failure is reported, the other figure still drawn: `common.draw_figures`)."""
    seeds = [t.seed for t in tables]

    def training_curve(path):
        plot_training_curve(path, np.array([t.returns for t in tables]), [c[0] for c in tables[0].checks],
                            title=f"{title}: training return over {len(seeds)} seeds")

    def paths(path):
        planners = planners_for(mdp, tables[0].q, config.max_steps)
        plot_paths(path, grid_map, {n: planners[n](plot_start) for n in PLANNER_NAMES}, DISPLAY_NAMES,
                   title=f"{grid_map.name}: paths of QL, Dijkstra, A*, BFS and the exact optimum from cell "
                         f"{plot_start.cell}, heading {plot_start.heading} (QL: the seed-{seeds[0]} table)")

    return draw_figures(out, files, (("training_curve.png", training_curve), ("paths.png", paths)), say)


def study_meta(args, grid_map, mdp, config, tables, train_s, compile_s, n_starts, vi_gap) -> dict:
    """The ``meta`` record of summary.json: what was run, how, and how long training took."""
    seeds = [t.seed for t in tables]
    schedule = args.schedule
    return {
        "map": grid_map.name,
        "map_hash": grid_map.content_hash,
        "cell_size": grid_map.cell_size,
        "reward_weights": mdp.weights.to_dict(),
        "forward_cost": mdp.weights.forward_cost,
        "turn_cost": mdp.weights.turn_cost,
        "schedule": schedule,
        "moves": mdp.moves,
        "diagonal_penalty": -mdp.weights.diagonal or 0.0,
        "n_states": mdp.n_states,
        "config": {k: getattr(config, k) for k in config.__dataclass_fields__},
        "seeds": seeds,
        "start_poses": n_starts,
        "training_time_s": {"mean": float(np.mean(train_s)), "sd": float(np.std(train_s)),
                            "note": "per table, kernel compilation excluded (compiled beforehand)"},
        "kernel_preparation_s": compile_s,
        "ql_not_converged_at_checks": {str(t.seed): [list(c) for c in t.checks] for t in tables},
        "ql_seeds_converged_at_first_check": sum(1 for t in tables if t.checks and t.checks[0][1] == 0),
        "discounted_optimum_gap": vi_gap,
        "planning_time": f"median of {args.repeats} calls per start pose; MDP tables, Q-table loading and "
        "kernel compilation excluded; the optimum's is the walk along its cost-to-go, computed once for every "
        "start (optimal_cost_to_go_s)",
        "path_length_cells_m": "path_length_m + one cell: the cells of the path including the start, as the "
        "published baseline rows count length",
    }


def run_study(args, grid_map, plot_start: Pose, files: RunFiles) -> tuple[dict, list[str]]:
    """The study's steps in order; every output is written as soon as it is finished."""
    map_name, schedule = args.map_name, args.schedule
    t_start = time.perf_counter()
    with phase(f"building the MDP of {map_name} ({args.reward} rewards)"):
        mdp = build_mdp(grid_map, study_weights(args.reward, args), moves=args.moves)
    overrides = {} if args.episodes is None else {"episodes": args.episodes}
    config = QLearningConfig.preset(schedule, **overrides)
    out: FilePath = args.out
    starts = all_start_poses(grid_map)
    if args.moves == 8:  # the same poses as the orthogonal model's, headings in 45-degree units
        starts = [Pose(p.row, p.col, 2 * p.heading, 8) for p in starts]
    seeds = [args.first_seed + i for i in range(args.seeds)]
    compile_s = warm_up_kernels()

    # 1. Train.
    tables, train_s = train_tables(mdp, config, seeds, out, files)
    # 2. Evaluate every planner from every start pose; the per-start rows go to disk first.
    timings: dict = {}
    rows = [r | {"moves": args.moves} for r in evaluate_all(mdp, tables, config, starts, args.repeats, timings)]
    files.add(write_csv(out / "per_start.csv", rows, PER_START_FIELDS + ("moves",)))
    # The exact discounted optimum: how much of QL's gap the discount factor alone explains.
    with phase(f"value iteration (the exact gamma={config.gamma} optimum) and its greedy paths"):
        q_star = value_iteration(mdp, config.gamma)
        vi_rows, _ = evaluate_planner("vi_greedy", lambda s: plan_ql(mdp, q_star, s, config.max_steps), starts,
                                      grid_map, mdp.weights, 1)

    # 3. Summaries. A failure here must not cost the per-start results or the figures.
    try:
        summary = summarize_planners(rows, map_name, grid_map.cell_size)
        meta = study_meta(args, grid_map, mdp, config, tables, train_s, compile_s, len(starts),
                          optimality_gap(rows + vi_rows, "vi_greedy"))
        meta["optimal_cost_to_go_s"] = timings.get("optimal_cost_to_go_s")
    except Exception as exc:
        say(f"error: could not summarise the results: {type(exc).__name__}: {exc}; the tables and "
            "per_start.csv are kept")
        with phase("drawing training_curve.png and paths.png"):
            failed = grid_figures(out, files, grid_map, mdp, tables, config, plot_start,
                                  f"{map_name}: Q-learning ({schedule})")
        return None, ["the summary"] + failed
    files.add(write_json(out / "summary.json", {"meta": meta, "planners": summary}))
    files.add(write_csv(out / "summary.csv", summary, SUMMARY_FIELDS))

    # 4. Physical execution of a seeded sample of start poses (stored run by run; --resume).
    if args.simulate:
        sim_rows = simulate_sample(grid_map, mdp, tables[0], starts, args, schedule)
        write_csv(out / "sim_per_start.csv", sim_rows, list(sim_rows[0]))
        for rec in summary:
            rec.update(summarize_sim(sim_rows, rec["planner"]))
        meta["simulation"] = {
            "controller": args.controller,
            "starts": len(sim_rows) // len(PLANNER_NAMES),
            "starts_asked": args.starts,
            "sample_seed": args.sim_seed,
            "ql_table_seed": seeds[0],
            "means": "time, effort, energy and tracking over the successful runs only (sim_runs_ok of sim_runs); "
            "a run whose plan failed is a failed run",
        }
        write_json(out / "summary.json", {"meta": meta, "planners": summary})
        write_csv(out / "summary.csv", summary, SUMMARY_FIELDS)

    # 5. Figures.
    with phase("drawing training_curve.png and paths.png"):
        failed = grid_figures(out, files, grid_map, mdp, tables, config, plot_start,
                              f"{map_name}: Q-learning ({schedule})")

    print(f"\n{map_name}: {grid_map.rows} x {grid_map.cols} grid, {len(grid_map.free_cells)} free cells, "
          f"{grid_map.n_targets} targets\n")
    print(format_table(summary, map_name, DISPLAY_NAMES, study_note({"meta": meta, "planners": summary})))
    if args.simulate:
        print(f"\nPhysical execution in MuJoCo ({args.controller} controller, {meta['simulation']['starts']} "
              f"start poses sampled with seed {args.sim_seed}; QL: the seed-{seeds[0]} table):\n")
        print(format_sim_table(summary, DISPLAY_NAMES))
    print(f"\nTotal run time {time.perf_counter() - t_start:.0f} s. Results in {out}/ (listed in manifest.json)")
    return {"meta": meta, "planners": summary}, failed


if __name__ == "__main__":
    main()
