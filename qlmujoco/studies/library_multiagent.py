"""Dissertation chapter 3: many robots in the two-floor library, Tables 6 to 8 and Figures 18 and 19.

For each training seed (``--seeds``, default 0) trains the shared Q-table with curriculum and
transfer learning (stages 1 to 4) and the arrival check (`qlmujoco.fleet.certificate`),
and plain Q-learning at Table 6's budgets and beyond (its success-vs-episodes curve), then serves
100 seeded streams of 10 books with 1 to 9, 12 and 16 robots by every method: ``ql_cl_tl`` (ours),
``ql_plain_13950``, ``ql_plain_27900``, ``ql_plain_139500``, the centralized ``prioritized`` and
``cbs`` planners, and the ``lower_bound``. Each seed has its own task streams; every method and
fleet size of a seed serves the same ones.

Prints Table 8 per seed with the published values beside ours, the mean, min and max over the
seeds, eq. 3.7's efficiency (Figure 19), Table 6's training times, Table 7's visited states, the
arrival check's counts, the livelocks and plain Q-learning's curve; writes ``--out`` (default
``results/library_multiagent/``): ``summary.csv``, ``summary.json`` (one record per seed, method
and fleet size, and with several seeds one aggregate record per method and size),
``training.json``, ``training_returns.npz``, ``tables/seed_NN.npz`` (ours), ``runs.jsonl`` (the
record store ``--resume`` continues) and the figures ``steps_and_efficiency.png``,
``training.png``, ``plain_ql.png``.

Every record says what ran (``label``: ``ql_cl_tl + arrival check + stage 4 x10`` for the
default, ``ql_cl_tl (Tables 4-5)`` with ``--fleet-scale 1 --no-certify``) and carries its
``training_episodes`` and ``training_seconds`` (every episode: curriculum, stage 4, the arrival
check's repairs), 95 % intervals (``success_ci_low`` / ``_high``, Wilson's; ``<mean>_ci_low`` /
``_high``, Student's t over the runs; aggregates over seeds: t over the seeds), ``livelocks``
(runs of the greedy fleet in which a joint state repeated with no event in between,
`qlmujoco.fleet.executor.find_livelock`), ``eval_seed`` and ``bay_order``. ``--eval-seed N``
serves streams drawn from N, apart from every training seed's (the same streams for every seed);
``--bay-order authors`` the authors' fixed bay order; ``--livelock-rule escape`` adds
``ql_cl_tl_escape``, the same table with the escape rule on the same streams;
``--allocation auction`` hands the books out by an auction at time 0 instead of the fixed queue
(`qlmujoco.fleet.allocation`; records carry ``allocation``);
``--lifts resource`` makes each channel a lift car with call, door and travel times, a capacity,
landing queues and no contact inside (`qlmujoco.fleet.lifts`; the learned fleets only; records
carry ``lifts`` and, with resource, the ``lift_*`` times and capacity);
``--cbs-budgets 50 500 5000`` one CBS method per budget (``cbs``, ``cbs_500``, ``cbs_5000``;
records carry ``cbs_budget`` and ``cbs_fallback_share``); ``--centralized ql_shared ql_fleet_escape
...`` the learned floor-state tables of the warehouse study on the library's streams
(`qlmujoco.fleet.lifelong.FLOOR_STATE`; records carry ``training_seed``, ``table_digest``,
``table_bytes`` and the table's ``training_seconds`` and ``training_episodes``).

Every training and evaluation job runs through `qlmujoco.store.compute` (``--jobs`` worker
processes, or ``--backend ray``), so an interrupted run loses nothing that finished.

Run: ``python -m experiments.library_multiagent [--seeds 0 1 2 3 4] [--runs N] [--simulate]``
(``--help`` for all options).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path as FilePath

from . import commands
from .common import (OneLineParser, add_lift_options, add_run_options, check_run_options, count, describe_load, finite,
                     lift_times, moves_type, study_run)
from .library_multiagent_jobs import ProgressBar, job, job_key, job_list, train_config
from .library_multiagent_methods import (DEFAULT_CBS_BUDGET, FLEET_SIZES, MIN_SUCCESSFUL_RUNS, STORE,  # noqa: F401
                                         TABLE_8, TABLE_8_QL)  # TABLE_8, TABLE_8_QL: report reads them here
from .library_multiagent_mujoco import mujoco_outputs
from .library_multiagent_outputs import figure_plain, figure_steps, figure_training, write_summary, write_training
from .library_multiagent_records import build_records, published_efficiency  # noqa: F401 (report)
from .library_multiagent_tables import (table_6, table_7, table_8, table_cbs_budgets, table_certificate, table_common,
                                        table_livelocks, table_plain_curve, table_pooled, table_seeds)
from qlmujoco.cli import RunFiles, say
from qlmujoco.fleet import allocation, tasks, train
from qlmujoco.fleet.curriculum import CURRICULA
from qlmujoco.fleet.lifelong import LIFELONG
from qlmujoco.fleet.layout import load_library
from qlmujoco.fleet.rules import MAX_FLEET_STEPS, Rewards, n_states
from qlmujoco.grid import MapError
from qlmujoco.store import compute, keep_only




LIBRARY_MOVES = (" (the two-floor library's fleet moves along 4-connected cells and lifts, four moves and wait; "
                 "diagonal moves, --moves 8, are an option of the single-robot MDP and its studies)")


def parse_args(argv=None) -> argparse.Namespace:
    """The options, every one checked, the library loaded (``args.library_map``) and the fleet
    sizes checked against its free cells, before any work: a bad one is one line, exit 2."""
    ap = OneLineParser(prog=commands.prog("library_multiagent"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=count("--runs"), default=100, help="book streams per fleet size (default 100)")
    ap.add_argument("--books", type=count("--books"), default=10, help="books per stream (default 10)")
    ap.add_argument("--robots", type=count("--robots"), nargs="+", default=list(FLEET_SIZES),
                    help="fleet sizes (default 1..9 12 16)")
    seeds = ap.add_mutually_exclusive_group()
    seeds.add_argument("--seeds", type=count("--seeds", 0), nargs="+", default=None,
                       help="training seeds, one table each, each with its own task streams (default 0)")
    seeds.add_argument("--seed", type=count("--seed", 0), default=None, help="one training seed (--seeds N)")
    ap.add_argument("--handover", choices=tasks.HANDOVER_RULES, default="ours",
                    help="when a robot that delivered on floor 1 takes its next book: at once (ours, default) "
                         "or on floor 0 (the authors' evaluation)")
    ap.add_argument("--gamma", type=finite("--gamma", 0, 1), default=0.9,
                    help="discount factor (default 0.9, Table 4; the authors' code 0.99)")
    ap.add_argument("--n-cells", type=finite("--n-cells", 0), default=Rewards().n_cells,
                    help="N_cells of eq. 3.4 (default 27, see rules.RULES)")
    ap.add_argument("--episode-scale", type=finite("--episode-scale", 0), default=1.0,
                    help="multiply every training budget (default 1: the dissertation's; smaller for quick checks)")
    ap.add_argument("--fleet-scale", type=finite("--fleet-scale", 0), default=train.FLEET_SCALE,
                    help=f"multiply stage 4's budget (default {train.FLEET_SCALE:g}; 1 is Table 5's, train.RULES 11)")
    ap.add_argument("--curriculum", choices=CURRICULA, default="table",
                    help="stages 1-4's numbers: table (Tables 4 and 5, default) or generated from the layout "
                         "(qlmujoco.fleet.curriculum; docs/curriculum.md)")
    ap.add_argument("--no-certify", action="store_true",
                    help="no arrival check and no training from its failing states (train.RULES 10)")
    ap.add_argument("--encounter-sample", type=count("--encounter-sample"), default=None,
                    help="arrival-check a seeded sample of this many two-robot encounters (default: all of them)")
    ap.add_argument("--eval-seed", type=count("--eval-seed", 0), default=None,
                    help="draw the evaluation streams from this seed, apart from every training seed's, the same "
                         "streams for every training seed (default: each training seed's own streams)")
    ap.add_argument("--livelock-rule", choices=("none", "escape"), default="none",
                    help="escape: also run ours with the livelock escape rule on the same streams "
                         "(method ql_cl_tl_escape; kernels.policy_episode)")
    ap.add_argument("--allocation", choices=allocation.ALLOCATIONS, default="queue",
                    help="who takes which book: the fixed queue (default, robot i takes book i) or an auction at "
                         "time 0, the lowest estimated cost (moves to the bay plus bay to delivery point) taking "
                         "each book in turn (qlmujoco.fleet.allocation)")
    add_lift_options(ap, "the learned fleets only; pass --no-centralized; qlmujoco.fleet.lifts.LIFT_RULES")
    dep = ap.add_argument_group("departures from the authors' code (train.RULES, rules.RULES; README)")
    dep.add_argument("--stage4-books", choices=("table5", "authors"), default="table5",
                     help="books per stage-4 level: Table 5's 3/4/5 (default) or the authors' code's 4/6/8")
    dep.add_argument("--delivery-bootstrap", choices=("ours", "authors"), default="ours",
                     help="a delivery bootstraps from the next book's state (ours) or from the returning state (authors)")
    dep.add_argument("--distance", choices=("channel", "stacked"), default="channel",
                     help="eq. 3.3 across floors: via the nearest channel (ours) or on the authors' stacked grid")
    dep.add_argument("--centralized-follow", choices=("index", "any"), default="index",
                     help="the planners' robots follow only a lower index, as the learned executor's (default), or any")
    dep.add_argument("--bay-order", choices=tasks.BAY_ORDERS, default="uniform",
                     help="the books' bays: each uniform (ours, default) or the authors' fixed order (tasks.AUTHORS_BAY_ORDER)")
    cbs = ap.add_mutually_exclusive_group()
    cbs.add_argument("--cbs-budgets", type=count("--cbs-budgets"), nargs="+", default=None,
                     help="CBS budgets per assignment event, high-level expansions, one CBS method each "
                          "(cbs at 50, cbs_N at N; default 50; reproducible, unlike a time budget)")
    cbs.add_argument("--cbs-nodes", type=count("--cbs-nodes"), default=None, help="one CBS budget (--cbs-budgets N)")
    ap.add_argument("--centralized", nargs="+", choices=("prioritized", "cbs") + LIFELONG,
                    default=["prioritized", "cbs"],
                    help="centralized planners (default prioritized cbs; pibt and lacam are the warehouse study's "
                         "lifelong planners, under the same movement rule: qlmujoco.fleet.lifelong; ql_shared, "
                         "ql_shared_escape, ql_fleet and ql_fleet_escape its learned floor-state tables, one per "
                         "training seed: docs/warehouse_learned.md)")
    ap.add_argument("--no-centralized", action="store_true", help="skip the centralized planners")
    ap.add_argument("--no-learned", action="store_true",
                    help="skip our curriculum + transfer table (the planners and the bound alone, on the same streams)")
    ap.add_argument("--no-plain", action="store_true", help="skip plain Q-learning (Table 6's baseline and its curve)")
    ap.add_argument("--library", default="library_2floor", help="library map file or shipped name")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "library_multiagent", help="output folder")
    add_run_options(ap, f"keep the records in OUT/{STORE} and the saved tables, compute only the others")
    mj = ap.add_argument_group("MuJoCo")
    mj.add_argument("--video", type=FilePath, default=None, help="render one 3-robot run of ours to this MP4")
    mj.add_argument("--simulate", action="store_true", help="drive a seeded sample of our runs in MuJoCo")
    mj.add_argument("--sim-runs", type=count("--sim-runs"), default=3,
                    help="runs per fleet size for --simulate, a seeded sample of the grid runs that finished (default 3)")
    ap.add_argument("--moves", type=moves_type(allowed=(4,), why=LIBRARY_MOVES), default=4,
                    help="action model: 4 only (the fleet's four moves and wait); --moves 8 is the single-robot MDP's")
    args = ap.parse_args(argv)
    args.seeds = args.seeds if args.seeds is not None else [0 if args.seed is None else args.seed]
    args.seeds = list(dict.fromkeys(args.seeds))
    args.robots = sorted(set(args.robots))
    budgets = args.cbs_budgets or [args.cbs_nodes or DEFAULT_CBS_BUDGET]
    args.cbs_budgets = list(dict.fromkeys(budgets))
    args.cbs_nodes = args.cbs_budgets[0]
    check_run_options(ap, args)
    if args.curriculum == "generated" and args.stage4_books != "table5":
        ap.error(f"--stage4-books {args.stage4_books}: the generated curriculum derives stage 4's books from the "
                 "layout; pass --curriculum table or leave --stage4-books out")
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        ap.error(f"--video {args.video}: the name must end in .mp4")
    try:
        args.library_map = load_library(args.library)
    except (MapError, OSError, ValueError) as exc:
        ap.error(f"--library: {exc}")
    check_lifts(ap, args)
    free = args.library_map.n_nodes
    if args.allocation == "auction" and args.robots[-1] > args.books:
        ap.error(f"--allocation auction: --robots {args.robots[-1]} is more than --books {args.books}; the auction "
                 f"needs at least one book per robot (pass --robots up to {args.books}, or more --books)")
    if args.robots[-1] > free:
        ap.error(f"--robots {args.robots[-1]}: {args.library_map.name} has {free} free cells, so at most {free} robots")
    return args


def check_lifts(ap, args) -> None:
    """``args.lift_times`` (`lifts.LiftTimes`, None for teleport); a lift option with ``--lifts
    teleport``, or ``--lifts resource`` with a method it does not cover, is refused in one line."""
    args.lift_times = lift_times(ap, args)
    if args.lift_times is None:
        return
    if not args.no_centralized:
        ap.error("--lifts resource covers the learned fleets only (the centralized planners' lifts are the warehouse "
                 "study's: warehouse_study --problem library --lifts resource): pass --no-centralized")
    if args.livelock_rule != "none":
        ap.error("--lifts resource: the livelock escape rule is not built for lifts (pass --livelock-rule none)")


# ----------------------------------------------------------------------------------------------


def main(argv=None) -> dict:
    """The study; exits 2 on a bad option, 130 on Ctrl-C (the finished jobs stay in OUT/runs.jsonl
    for --resume). The backend is joined before the output folder is touched."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    load_start = describe_load()
    with study_run(args, [STORE] + ([] if args.no_learned else [f"tables/seed_{s:02d}.npz" for s in args.seeds])) as files:
        return run_study(args, files, t_start, load_start)


def run_study(args, files: RunFiles, t_start: float, load_start: str) -> dict:
    library = args.library_map
    say(f"{library.name}: {n_states(library):,} states; seeds {args.seeds}; {args.runs} streams of {args.books} books"
        f" per fleet size {args.robots}; hand-over: {args.handover}; allocation: {args.allocation}; lifts: {args.lifts}"
        f"{'' if args.lift_times is None else ' ' + str(args.lift_times.to_dict())} ({load_start})")
    say("preparing the fleet's compiled kernels ...")
    compile_s = train.warm_up(library)
    say(f"  ready in {compile_s:.1f} s")
    job_tasks = job_list(args)
    keys = [job_key(t, library) for t in job_tasks]
    results = compute(keys, job_tasks, job, args.out / STORE, resume=args.resume, required=("kind",),
                      backend=args.backend, jobs=args.jobs, address=args.address, progress=ProgressBar(), what="jobs")
    keep_only(args.out / STORE, keys)  # the store now holds this run's records and no others
    files.add(args.out / STORE)
    for s in args.seeds:
        if (args.out / "tables" / f"seed_{s:02d}.npz").exists():
            files.add(args.out / "tables" / f"seed_{s:02d}.npz")
    records, training = build_records(args, results)
    ours = {sd: training[sd]["ql_cl_tl"] for sd in args.seeds if "ql_cl_tl" in training.get(sd, {})}
    evaluation_s = time.perf_counter() - t_start
    meta = {"study": "library_multiagent", "library": library.name, "seeds": args.seeds, "runs": args.runs,
            "books": args.books, "robots": args.robots,
            "handover": args.handover, "centralized_follow": args.centralized_follow,
            "config": train_config(args).to_dict(), "compile_seconds": compile_s,
            "jobs": args.jobs, "backend": args.backend, "resumed": args.resume, "load_at_start": load_start,
            "n_states": n_states(library), "run_time_s": time.perf_counter() - t_start,
            "eval_seed": args.eval_seed, "bay_order": args.bay_order, "allocation": args.allocation,
            "lifts": args.lifts, "lift_times": None if args.lift_times is None else args.lift_times.to_dict(),
            "livelock_rule": args.livelock_rule, "curriculum": args.curriculum,
            "cbs_budgets": args.cbs_budgets,
            # the arrival check's final counts (the key keeps its old name, which the report reads)
            "certificate": {str(sd): ours[sd].get("not_arriving_final") for sd in ours},
            "training_seconds": {str(sd): ours[sd]["total_seconds"] for sd in ours},
            "centralized": [] if args.no_centralized else args.centralized}
    write_summary(args.out, records, meta, files)
    write_training(args.out, training, meta, files)
    figure_steps(args.out, records, args.seeds, files)
    if args.seeds[0] in ours:
        figure_training(args.out, ours[args.seeds[0]], files)
    if not args.no_plain:
        figure_plain(args.out, training, records, files)
    for s in args.seeds:
        print(f"\nTable 8, seed {s} (success over every run; steps/robot and total over the successful runs, '-' with"
              f" fewer than {MIN_SUCCESSFUL_RUNS}; 'all runs': every run, an unfinished robot at the {MAX_FLEET_STEPS}-step"
              f" cap; E norm = eq. 3.7 over 1-9 robots):")
        print(table_8(records, s))
    if len(args.seeds) > 1:
        print(f"\nOurs over the seeds {args.seeds}:")
        print(table_seeds(records))
        print(f"\nEvery method over the seeds {args.seeds} (success over all {len(args.seeds)} x {args.runs} runs with"
              " Wilson's 95 % interval; steps/robot: the mean of the seeds' means, over the successful runs and over"
              " every run):")
        print(table_pooled(records))
    if not args.no_centralized:
        for s in args.seeds[:1]:
            print(f"\nTotal steps on the runs ours, prioritized and CBS all finished (seed {s}):")
            print(table_common(records, s))
    if ours:
        print("\nThe arrival check (train.RULES 10): states and encounters whose greedy policy never arrives:")
        print(table_certificate(training))
    print("\nLivelocks (a joint state repeated with no event in between: the greedy fleet cycles for ever), runs of"
          f" {args.runs} per seed{', with and without the escape rule on the same streams' if args.livelock_rule == 'escape' else ''}:")
    print(table_livelocks(records))
    if not args.no_centralized and len(args.cbs_budgets) > 1:
        print("\nCBS budgets (expansions per assignment event): success, total steps on the successful runs and the"
              " share of events that fell back to prioritized planning:")
        print(table_cbs_budgets(records))
    for s in [sd for sd in args.seeds[:1] if sd in ours]:
        print(f"\nTable 6 (training time, seed {s}; this machine, {load_start}):")
        print(table_6(training, records, s))
        print("\nTable 7 (distinct states visited):")
        print(table_7(training, s, n_states(library)))
    if not args.no_plain:
        print("\nPlain Q-learning, one robot: Table 6's budgets do not reproduce its success here:")
        print(table_plain_curve(training, records))
    if args.video is not None or args.simulate:
        mujoco_outputs(args, files)
    files.finish()
    total = time.perf_counter() - t_start
    print(f"\nwrote {args.out}/ (summary.csv, summary.json, training.json, training_returns.npz, figures); "
          f"total time {total:.0f} s (training and evaluation {evaluation_s:.0f} s; {load_start}, at the end {describe_load()})")
    return {"records": records, "training": training}


if __name__ == "__main__":
    main()
