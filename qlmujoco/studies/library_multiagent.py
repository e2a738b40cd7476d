"""Dissertation chapter 3: many robots in the two-floor library, Tables 6 to 8 and Figures 18 and 19.

For each training seed (``--seeds``, default 0) trains the shared Q-table with curriculum and
transfer learning (stages 1 to 4) and the convergence certificate (`qlmujoco.fleet.certificate`),
and plain Q-learning at Table 6's budgets and beyond (its success-vs-episodes curve), then serves
100 seeded streams of 10 books with 1 to 9, 12 and 16 robots by every method: ``ql_cl_tl`` (ours),
``ql_plain_13950``, ``ql_plain_27900``, ``ql_plain_139500``, the centralized ``prioritized`` and
``cbs`` planners, and the ``lower_bound``. Each seed has its own task streams; every method and
fleet size of a seed serves the same ones.

Prints Table 8 per seed with the published values beside ours, the mean, min and max over the
seeds, eq. 3.7's efficiency (Figure 19), Table 6's training times, Table 7's visited states, the
certificate's counts and plain Q-learning's curve; writes ``--out`` (default
``results/library_multiagent/``): ``summary.csv``, ``summary.json`` (one record per seed, method
and fleet size, and with several seeds one aggregate record per method and size),
``training.json``, ``training_returns.npz``, ``tables/seed_NN.npz`` (ours), ``runs.jsonl`` (the
record store ``--resume`` continues) and the figures ``steps_and_efficiency.png``,
``training.png``, ``plain_ql.png``.

Every training and evaluation job runs through `qlmujoco.store.compute` (``--jobs`` worker
processes, or ``--backend ray``), so an interrupted run loses nothing that finished.

Run: ``python -m experiments.library_multiagent [--seeds 0 1 2 3 4] [--runs N] [--simulate]``
(``--help`` for all options).
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import io
import json
import math
import sys
import time
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import (OneLineParser, moves_type, add_run_options, check_run_options, count, describe_load, finite, pyplot,
                     save_figure, study_run)
from qlmujoco.cli import RunFiles, say
from qlmujoco.files import atomic_output, write_text
from qlmujoco.fleet import centralized, executor, tasks, train
from qlmujoco.fleet.layout import load_library, parse_library
from qlmujoco.fleet.rules import MAX_FLEET_STEPS, Rewards, n_states
from qlmujoco.grid import MapError
from qlmujoco.store import compute, keep_only

FLEET_SIZES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 12, 16)
PUBLISHED_SIZES = tuple(range(1, 10))
"""Table 8's fleet sizes; eq. 3.7 is normalised over them (Figure 19)."""
PLAIN_CURVE = (13_950, 27_900, 55_800, 83_700, 111_600, 139_500)
"""Plain Q-learning budgets: Table 6's two, then multiples of the first up to one that reaches 100 %."""
EXTRA_PLAIN = 139_500
LEARNED = ("ql_cl_tl", "ql_plain_13950", "ql_plain_27900", f"ql_plain_{EXTRA_PLAIN}")
"""The learned methods of Table 8 (the other budgets of `PLAIN_CURVE` appear in the curve only)."""
PLANNED = ("prioritized", "cbs")
METHODS = LEARNED + PLANNED + ("lower_bound",)
COMMON = ("ql_cl_tl",) + PLANNED
"""The methods whose jointly finished runs `table_common` compares on."""
DISPLAY = {
    "ql_cl_tl": "ours: Q-learning, curriculum + transfer",
    "ql_plain_13950": "plain Q-learning, 13,950 episodes",
    "ql_plain_27900": "plain Q-learning, 27,900 episodes",
    f"ql_plain_{EXTRA_PLAIN}": "plain Q-learning, 139,500 episodes",
    "prioritized": "prioritized planning (centralized)",
    "cbs": "CBS (centralized)",
    "lower_bound": "lower bound (one robot, shortest legs)",
}
MIN_SUCCESSFUL_RUNS = 10
"""A mean over the successful runs is shown (table, figure) only when at least this many runs succeeded."""
STORE = "runs.jsonl"
CHUNK_RUNS = 10
"""Runs per centralized job (CBS dominates the run time; small jobs spread over the workers and resume finely)."""

TABLE_8 = {  # robots: (steps per robot, total steps, success %), "Ours"
    1: (236.08, 236.08, 100.0), 2: (129.15, 258.30, 100.0), 3: (92.73, 278.19, 99.0),
    4: (74.74, 298.96, 99.0), 5: (63.34, 316.70, 99.0), 6: (58.33, 349.98, 96.0),
    7: (58.22, 407.54, 95.0), 8: (49.26, 394.08, 97.0), 9: (48.72, 438.48, 94.0),
}
TABLE_8_QL = {"ql_plain_13950": (246.0, 246.0, 85.0), "ql_plain_27900": (238.0, 238.0, 85.0)}
TABLE_6 = {  # method: (episodes, hours, success %)
    "ql_plain_13950": (13_950, 12.38, 85.0), "ql_plain_27900": (27_900, 23.98, 93.0), "ql_cl_tl": (13_950, 1.16, 100.0),
}
STAGE4_HOURS = 11.67


# ----------------------------------------------------------------------------------------------
# Arguments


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
    ap.add_argument("--no-certify", action="store_true",
                    help="no convergence certificate and no training from its failing states (train.RULES 10)")
    ap.add_argument("--encounter-sample", type=count("--encounter-sample"), default=None,
                    help="certify a seeded sample of this many two-robot encounters (default: all of them)")
    dep = ap.add_argument_group("departures from the authors' code (train.RULES, rules.RULES; README)")
    dep.add_argument("--stage4-books", choices=("table5", "authors"), default="table5",
                     help="books per stage-4 level: Table 5's 3/4/5 (default) or the authors' code's 4/6/8")
    dep.add_argument("--delivery-bootstrap", choices=("ours", "authors"), default="ours",
                     help="a delivery bootstraps from the next book's state (ours) or from the returning state (authors)")
    dep.add_argument("--distance", choices=("channel", "stacked"), default="channel",
                     help="eq. 3.3 across floors: via the nearest channel (ours) or on the authors' stacked grid")
    dep.add_argument("--centralized-follow", choices=("index", "any"), default="index",
                     help="the planners' robots follow only a lower index, as the learned executor's (default), or any")
    ap.add_argument("--cbs-nodes", type=count("--cbs-nodes"), default=50,
                    help="CBS budget per assignment event, high-level expansions (default 50; reproducible, unlike a time budget)")
    ap.add_argument("--no-centralized", action="store_true", help="skip the prioritized and CBS planners")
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
    check_run_options(ap, args)
    if args.video is not None and args.video.suffix.lower() != ".mp4":
        ap.error(f"--video {args.video}: the name must end in .mp4")
    try:
        args.library_map = load_library(args.library)
    except (MapError, OSError, ValueError) as exc:
        ap.error(f"--library: {exc}")
    free = args.library_map.n_nodes
    if args.robots[-1] > free:
        ap.error(f"--robots {args.robots[-1]}: {args.library_map.name} has {free} free cells, so at most {free} robots")
    return args


AUTHORS_FLEET_LEVELS = ((2, 4, 5000), (3, 6, 3000), (4, 8, 2000))
"""Stage 4 in the authors' ``training.py``: Table 5's robots and epochs with 4, 6 and 8 books."""


def train_config(args) -> train.TrainConfig:
    return train.TrainConfig(gamma=args.gamma, rewards=Rewards(n_cells=args.n_cells), episode_scale=args.episode_scale,
                             fleet_scale=args.fleet_scale, certify=not args.no_certify,
                             encounter_sample=args.encounter_sample,
                             fleet_levels=AUTHORS_FLEET_LEVELS if args.stage4_books == "authors" else train.FLEET_LEVELS,
                             delivery_bootstrap="return" if args.delivery_bootstrap == "authors" else "next_book",
                             distance=args.distance)


# ----------------------------------------------------------------------------------------------
# Jobs (`store.compute`): each a top-level function of a JSON-serialisable task, one record each


def _runs_record(runs: list, max_steps: int) -> dict:
    """Per-run lists of a block of `executor.FleetRun`: success, steps per robot (a robot that had
    not finished when the run ended counts ``max_steps``), total steps, makespan, why it failed."""
    spr, spr_all, total, total_all = [], [], [], []
    for r in runs:
        steps = np.asarray(r.steps_per_robot, dtype=float)
        done = r.stages[-1] == tasks.DONE if r.stages is not None else np.ones(steps.size, bool)
        capped = np.where(done, steps, float(max_steps))
        spr.append(float(steps.mean()))
        spr_all.append(float(capped.mean()))
        total.append(float(steps.sum()))
        total_all.append(float(capped.sum()))
    return {"success": [bool(r.success) for r in runs], "steps_per_robot": spr, "steps_per_robot_all": spr_all,
            "total_steps": total, "total_steps_all": total_all, "makespan": [float(r.makespan) for r in runs],
            "failure": [r.failure.split(":")[0] for r in runs], "delivered": [int(r.books_delivered) for r in runs]}


def _job(task: dict) -> dict:
    """One job: ``task["kind"]`` is ``learned`` (train a table, evaluate it at every fleet size),
    ``planned`` (a block of runs of a centralized planner) or ``bound`` (the lower bound)."""
    library = parse_library(task["library_text"], name=task["library_name"])
    return {"learned": _learned_job, "planned": _planned_job, "bound": _bound_job}[task["kind"]](library, task)


def _config_of(d: dict) -> train.TrainConfig:
    d = dict(d)
    d["rewards"] = Rewards(**d["rewards"])
    d["fleet_levels"] = tuple(tuple(v) for v in d["fleet_levels"])
    return train.TrainConfig(**d)


def _learned_job(library, task: dict) -> dict:
    config = _config_of(task["config"])
    t0 = time.perf_counter()
    if task["method"] == "ql_cl_tl":
        result = train.train_curriculum(library, config, task["seed"])
    else:
        result = train.train_plain(library, config.episodes(task["budget"]), config, task["seed"])
    wall = time.perf_counter() - t0
    if task.get("table_path"):
        train.save_fleet_table(result, task["table_path"])
    fleet = {}
    for n in task["robots"]:
        runs = [executor.run_policy(library, result.q, t, rewards=config.rewards, handover=task["handover"])
                for t in tasks.evaluation_tasks(library, n, task["runs"], task["books"], task["seed"])]
        fleet[str(n)] = _runs_record(runs, MAX_FLEET_STEPS)
    return {"kind": "learned", "method": task["method"], "seed": task["seed"], "training": training_record(result, wall),
            "fleet": fleet, "table_sha256": hashlib.sha256(result.q.tobytes()).hexdigest()}


def _planned_job(library, task: dict) -> dict:
    all_tasks = tasks.evaluation_tasks(library, task["robots"], task["first_run"] + task["n_runs"], task["books"],
                                       task["seed"])[task["first_run"]:]
    out = [centralized.run_centralized_detailed(library, t, task["robots"], task["method"], budget_s=None,
                                                max_nodes=task["cbs_nodes"], handover=task["handover"],
                                                follow=task["follow"])
           for t in all_tasks]
    rec = _runs_record([o.run for o in out], MAX_FLEET_STEPS)
    rec.update({"kind": "planned", "method": task["method"], "seed": task["seed"], "robots": task["robots"],
                "first_run": task["first_run"], "seconds": float(sum(o.stats.seconds for o in out)),
                "cbs_calls": int(sum(o.stats.cbs_calls for o in out)),
                "cbs_fallbacks": int(sum(o.stats.cbs_fallbacks for o in out))})
    return rec


def _bound_job(library, task: dict) -> dict:
    ts = tasks.evaluation_tasks(library, task["robots"], task["runs"], task["books"], task["seed"])
    return {"kind": "bound", "seed": task["seed"], "robots": task["robots"],
            "totals": [float(centralized.lower_bound(library, t)) for t in ts]}


def _in_order(result: train.TrainedFleet) -> list:
    """Levels and certificate rounds in the order they ran: each stage's repairs follow its levels."""
    return sorted(result.levels + result.repairs, key=lambda r: (r.stage, r.phase == "repair"))


def _rounded(a: np.ndarray) -> list[float]:
    """Training returns to 5 significant digits (the store holds them as JSON)."""
    return [float(f"{x:.5g}") for x in np.asarray(a, dtype=float)]


def training_record(result: train.TrainedFleet, wall_s: float) -> dict:
    """What a trained table's job reports of its training (training.json); the return of every
    episode for ours only (plain Q-learning's would make the store ten times larger)."""
    stages_1_3 = sum(r.seconds for r in result.levels if r.stage in (1, 2, 3))
    return {
        "method": result.method, "seed": result.seed, "episodes": result.episodes,
        "levels": [r.summary() for r in result.levels], "repairs": [r.summary() for r in result.repairs],
        "returns": {f"{k:03d}_stage{r.stage}_{r.phase}_{r.level}": _rounded(r.returns)
                    for k, r in enumerate(_in_order(result))} if result.method == "ql_cl_tl" else {},
        "transfers": [{"name": n, "states": k} for n, k in result.transfers],
        "phase_states_visited": dict(result.phase_visited), "states_visited": int(result.visited.sum()),
        "stages_1_3_seconds": stages_1_3, "stage_4_seconds": result.curriculum_seconds - stages_1_3,
        "curriculum_seconds": result.curriculum_seconds, "certificate_seconds": result.repair_seconds,
        "check_seconds": result.check_seconds, "total_seconds": result.total_seconds, "wall_seconds": wall_s,
        **result.certificate,
        "config": result.config.to_dict(),
    }


def _key(task: dict, library) -> str:
    content = {k: v for k, v in task.items() if k not in ("library_text", "table_path")}
    content["library"] = library.content_hash
    return "fleet-v1-" + hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:32]


def job_list(args) -> list[dict]:
    """Every job of the study, longest first (so that the workers finish together)."""
    lib = args.library_map
    base = {"library_text": lib.to_text(), "library_name": lib.name, "books": args.books, "handover": args.handover}
    config = train_config(args).to_dict()
    out = []
    for s in args.seeds:
        out.append({**base, "kind": "learned", "method": "ql_cl_tl", "seed": s, "config": config,
                    "robots": args.robots, "runs": args.runs,
                    "table_path": str(args.out / "tables" / f"seed_{s:02d}.npz")})
    for s in args.seeds if not args.no_plain else ():
        for budget in PLAIN_CURVE:
            robots = args.robots if f"ql_plain_{budget}" in LEARNED else [n for n in args.robots if n == 1]
            out.append({**base, "kind": "learned", "method": f"ql_plain_{budget}", "seed": s, "budget": budget,
                        "config": config, "robots": robots or [1], "runs": args.runs})
    if not args.no_centralized:
        for n in sorted(args.robots, reverse=True):
            for method in ("cbs", "prioritized"):
                for s in args.seeds:
                    for first in range(0, args.runs, CHUNK_RUNS):
                        out.append({**base, "kind": "planned", "method": method, "seed": s, "robots": n,
                                    "first_run": first, "n_runs": min(CHUNK_RUNS, args.runs - first),
                                    "cbs_nodes": args.cbs_nodes if method == "cbs" else None,
                                    "follow": args.centralized_follow})
    for s in args.seeds:
        for n in args.robots:
            out.append({**base, "kind": "bound", "seed": s, "robots": n, "runs": args.runs})
    return out


class _Bar:
    """A `store.compute` progress callback: a tqdm bar over jobs on stderr."""

    def __init__(self):
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        from tqdm import tqdm

        if self.bar is None:
            self.bar = tqdm(total=total, desc=f"training and evaluating: {total} jobs", unit="job", file=sys.stderr)
        self.bar.n = done
        self.bar.refresh()
        if done == total:
            self.bar.close()


# ----------------------------------------------------------------------------------------------
# Records


def _mean(values, ok=None) -> float:
    a = np.asarray(values, dtype=float)
    if ok is not None:
        a = a[np.asarray(ok, dtype=bool)]
    return float(a.mean()) if a.size else float("nan")


def fleet_record(method: str, n: int, seed: int, runs: dict, seconds: float = float("nan")) -> dict:
    """One summary record from per-run lists (`_runs_record`): success over every run; steps and
    totals over the successful runs (NaN with fewer than `MIN_SUCCESSFUL_RUNS`) and over every run
    (a robot not finished when its run ended counted at the step cap)."""
    ok = np.asarray(runs["success"], dtype=bool)
    enough = ok.sum() >= min(MIN_SUCCESSFUL_RUNS, ok.size)
    reasons: dict[str, int] = {}
    for f, s in zip(runs["failure"], ok):
        if not s:
            reasons[f] = reasons.get(f, 0) + 1
    return {"method": method, "robots": int(n), "seed": int(seed), "runs": int(ok.size),
            "success_rate": float(ok.mean()) if ok.size else float("nan"), "successful_runs": int(ok.sum()),
            "steps_per_robot": _mean(runs["steps_per_robot"], ok) if enough else float("nan"),
            "steps_per_robot_all_runs": _mean(runs["steps_per_robot_all"]),
            "total_steps": _mean(runs["total_steps"], ok) if enough else float("nan"),
            "total_steps_all_runs": _mean(runs["total_steps_all"]),
            "makespan": _mean(runs["makespan"], ok) if enough else float("nan"),
            "failures": reasons, "seconds": seconds}


def build_records(args, results: list[dict]) -> tuple[list[dict], dict]:
    """Per-seed summary records of every method and fleet size, and the training records by seed."""
    per: dict[tuple, dict] = {}
    training: dict = {}
    bounds: dict[tuple, list] = {}
    planned: dict[tuple, list] = {}
    for r in results:
        if r["kind"] == "learned":
            training.setdefault(r["seed"], {})[r["method"]] = r["training"]
            for n, runs in r["fleet"].items():
                per[(r["seed"], r["method"], int(n))] = runs
        elif r["kind"] == "planned":
            planned.setdefault((r["seed"], r["method"], r["robots"]), []).append(r)
        else:
            bounds[(r["seed"], r["robots"])] = r["totals"]
    records = []
    for s in args.seeds:
        for n in args.robots:
            rows = []
            for m in LEARNED + tuple(f"ql_plain_{b}" for b in PLAIN_CURVE if f"ql_plain_{b}" not in LEARNED):
                if (s, m, n) in per:
                    rows.append((fleet_record(m, n, s, per[(s, m, n)]), per[(s, m, n)]))
            for m in PLANNED:
                blocks = sorted(planned.get((s, m, n), []), key=lambda b: b["first_run"])
                if blocks:
                    runs = {k: sum((b[k] for b in blocks), []) for k in blocks[0] if isinstance(blocks[0][k], list)}
                    rec = fleet_record(m, n, s, runs, seconds=sum(b["seconds"] for b in blocks))
                    calls = sum(b["cbs_calls"] for b in blocks)
                    rec["cbs_fallback_share"] = sum(b["cbs_fallbacks"] for b in blocks) / calls if calls else None
                    rows.append((rec, runs))
            if (s, n) in bounds:
                totals = bounds[(s, n)]
                runs = {"success": [True] * len(totals), "steps_per_robot": [t / n for t in totals],
                        "steps_per_robot_all": [t / n for t in totals], "total_steps": totals,
                        "total_steps_all": totals, "makespan": [float("nan")] * len(totals),
                        "failure": [""] * len(totals)}
                rows.append((fleet_record("lower_bound", n, s, runs), runs))
            add_common(rows)
            records += [rec for rec, _ in rows]
    add_efficiency(records)
    if len(args.seeds) > 1:
        records += aggregate(records, args.seeds)
    return records, training


def add_common(rows: list[tuple[dict, dict]]) -> None:
    """``total_steps_common``: mean total steps on the runs ours, prioritized and CBS all finished."""
    by = {rec["method"]: runs for rec, runs in rows}
    common_methods = [m for m in COMMON if m in by]
    if not common_methods:
        return
    common = np.logical_and.reduce([np.asarray(by[m]["success"], bool) for m in common_methods])
    for rec, runs in rows:
        rec["common_runs"] = int(common.sum())
        rec["total_steps_common"] = (float(np.asarray(runs["total_steps"], float)[common].mean())
                                     if common.any() and len(runs["total_steps"]) == common.size else float("nan"))


def efficiency(success_rate: float, steps_one: float, steps: float, total: float) -> float:
    """Eq. 3.7, E_i = S_i R_i / N_i: success rate, R_i = steps per robot alone / with i robots,
    N_i the total steps (1/steps)."""
    if not (total > 0 and steps > 0) or not math.isfinite(steps_one):
        return float("nan")
    return success_rate * (steps_one / steps) / total


def add_efficiency(records: list[dict]) -> None:
    """``efficiency`` (eq. 3.7, each method against its own one-robot row of the same seed) and
    ``efficiency_normalized``: divided by the method's maximum over fleet sizes 1 to 9, as Figure 19
    and the published column are; NaN unless all of 1 to 9 were run and have an efficiency (at
    least `MIN_SUCCESSFUL_RUNS` successful runs each), so that the number never depends on which
    fleet sizes a run included or on a maximum over a few of them."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["method"], r.get("seed")), []).append(r)
    for rows in groups.values():
        one = next((r["steps_per_robot"] for r in rows if r["robots"] == 1), float("nan"))
        for r in rows:
            r["efficiency"] = efficiency(r["success_rate"], one, r["steps_per_robot"], r["total_steps"])
        ref = [r["efficiency"] for r in rows if r["robots"] in PUBLISHED_SIZES]
        complete = {r["robots"] for r in rows} >= set(PUBLISHED_SIZES) and bool(np.isfinite(ref).all())
        best = float(np.nanmax(ref)) if complete else float("nan")
        for r in rows:
            r["efficiency_normalized"] = r["efficiency"] / best if complete and best > 0 else float("nan")


AGGREGATED = ("success_rate", "steps_per_robot", "steps_per_robot_all_runs", "total_steps", "total_steps_all_runs",
              "efficiency_normalized")


def aggregate(records: list[dict], seeds: list[int]) -> list[dict]:
    """One record per method and fleet size over the seeds: ``<field>_mean``, ``_min``, ``_max``
    of `AGGREGATED` (NaN values left out), ``seeds`` and ``runs`` (all seeds together)."""
    out = []
    order = {m: i for i, m in enumerate(METHODS)}
    keys = sorted({(r["method"], r["robots"]) for r in records if "seed" in r},
                  key=lambda k: (order.get(k[0], len(order)), k[0], k[1]))
    for m, n in keys:
        rows = [r for r in records if r["method"] == m and r["robots"] == n and "seed" in r]
        rec = {"method": m, "robots": n, "seeds": [r["seed"] for r in rows], "runs": sum(r["runs"] for r in rows)}
        for f in AGGREGATED:
            v = np.array([r[f] for r in rows], dtype=float)
            v = v[np.isfinite(v)]
            rec[f"{f}_mean"], rec[f"{f}_min"], rec[f"{f}_max"] = ((float(v.mean()), float(v.min()), float(v.max()))
                                                                   if v.size else (float("nan"),) * 3)
        out.append(rec)
    return out


def published_efficiency() -> dict[int, float]:
    """Eq. 3.7 on Table 8's "Ours" rows, normalised by its maximum over 1 to 9 robots."""
    e = {n: s / 100 * (TABLE_8[1][0] / spr) / tot for n, (spr, tot, s) in TABLE_8.items()}
    top = max(e.values())
    return {n: v / top for n, v in e.items()}


# ----------------------------------------------------------------------------------------------
# Tables


def _f(v, digits=2, width=8) -> str:
    return f"{'-':>{width}}" if v is None or not math.isfinite(v) else f"{v:{width}.{digits}f}"


def _pct(v, width=7) -> str:
    return f"{'-':>{width}}" if v is None or not math.isfinite(v) else f"{100 * v:{width - 1}.0f}%"


def table_8(records: list[dict], seed: int) -> str:
    """Table 8 of one seed: every method, published values beside ours."""
    pub_e = published_efficiency()
    lines = [f"{'robots':>6} {'method':16s} {'success':>7} {'steps/robot':>11} {'all runs':>8} {'total':>8} {'E norm':>6}"
             f"   {'published: success':>18} {'steps':>7} {'total':>7} {'E norm':>6}"]
    rows = sorted((r for r in records if r.get("seed") == seed and r["method"] in METHODS),
                  key=lambda r: (r["robots"], METHODS.index(r["method"])))
    for r in rows:
        pub = TABLE_8.get(r["robots"]) if r["method"] == "ql_cl_tl" else (
            TABLE_8_QL.get(r["method"]) if r["robots"] == 1 else None)
        right = f"   {pub[2]:17.0f}% {pub[0]:7.2f} {pub[1]:7.2f}" if pub else ""
        if pub and r["method"] == "ql_cl_tl":
            right += f" {pub_e[r['robots']]:6.2f}"
        lines.append(f"{r['robots']:6d} {r['method']:16s} {_pct(r['success_rate'])} {_f(r['steps_per_robot'], 2, 11)}"
                     f" {_f(r['steps_per_robot_all_runs'], 2, 8)} {_f(r['total_steps'], 2, 8)}"
                     f" {_f(r['efficiency_normalized'], 2, 6)}{right}")
    return "\n".join(lines)


def table_seeds(records: list[dict], method: str = "ql_cl_tl") -> str:
    """Mean, min and max over the seeds of success and steps per robot (``method``)."""
    rows = [r for r in records if "seeds" in r and r["method"] == method]
    lines = [f"{'robots':>6} {'success mean':>12} {'min':>5} {'max':>5} {'published':>9} | {'steps/robot mean':>16}"
             f" {'min':>7} {'max':>7} | {'all runs mean':>13} {'min':>7} {'max':>7}"]
    for r in rows:
        pub = TABLE_8.get(r["robots"])
        lines.append(f"{r['robots']:6d} {_pct(r['success_rate_mean'], 12)} {_pct(r['success_rate_min'], 5)}"
                     f" {_pct(r['success_rate_max'], 5)} {(f'{pub[2]:8.0f}%' if pub else '        -')} |"
                     f" {_f(r['steps_per_robot_mean'], 2, 16)} {_f(r['steps_per_robot_min'], 2, 7)}"
                     f" {_f(r['steps_per_robot_max'], 2, 7)} | {_f(r['steps_per_robot_all_runs_mean'], 2, 13)}"
                     f" {_f(r['steps_per_robot_all_runs_min'], 2, 7)} {_f(r['steps_per_robot_all_runs_max'], 2, 7)}")
    return "\n".join(lines)


def table_common(records: list[dict], seed: int) -> str:
    """Total steps on the runs that ours and both planners all finished: the fair comparison of
    motion (averages over each method's own successes favour the method that fails the hard runs)."""
    by = {(r["method"], r["robots"]): r for r in records if r.get("seed") == seed}
    sizes = sorted({n for _, n in by})
    cols = [m for m in ("ql_cl_tl", "prioritized", "cbs", "lower_bound") if (m, sizes[0]) in by]
    if not all("common_runs" in by[(m, sizes[0])] for m in cols):
        return "(needs ours and the centralized planners)"
    lines = [f"{'robots':>6} {'runs':>5} " + " ".join(f"{m:>12}" for m in cols) + f" {'ours / cbs':>10}"]
    for n in sizes:
        vals = [by[(m, n)]["total_steps_common"] for m in cols]
        ratio = (by[("ql_cl_tl", n)]["total_steps_common"] / by[("cbs", n)]["total_steps_common"]
                 if ("cbs", n) in by else float("nan"))
        lines.append(f"{n:6d} {by[(cols[0], n)]['common_runs']:5d} " + " ".join(_f(v, 2, 12) for v in vals)
                     + f" {_f(ratio, 3, 10)}")
    return "\n".join(lines)


def table_6(training: dict, records: list[dict], seed: int) -> str:
    tr = training[seed]
    one = {r["method"]: r["success_rate"] for r in records if r["robots"] == 1 and r.get("seed") == seed}
    lines = [f"{'method':16s} {'episodes':>9} {'ours (s)':>9} {'published (h)':>13} {'speed-up':>9}"
             f" {'success 1 robot':>15} {'published':>9}"]
    ours = tr["ql_cl_tl"]
    times = {"ql_cl_tl": ours["stages_1_3_seconds"], **{m: v["total_seconds"] for m, v in tr.items() if m != "ql_cl_tl"}}
    episodes_of = {"ql_cl_tl": sum(lv["episodes"] for lv in ours["levels"] if lv["stage"] in (1, 2, 3)),
                   **{m: v["episodes"] for m, v in tr.items() if m != "ql_cl_tl"}}
    for m, (_, hours, success) in TABLE_6.items():
        if m not in times:
            continue
        lines.append(f"{m:16s} {episodes_of[m]:9,d} {times[m]:9.2f} {hours:13.2f}"
                     f" {hours * 3600 / max(times[m], 1e-9):9.0f}x {_pct(one.get(m, float('nan')), 15)} {success:8.1f}%")
    s4_eps = sum(lv["episodes"] for lv in ours["levels"] if lv["stage"] == 4)
    lines.append(f"{'ours stage 4':16s} {s4_eps:9,d} {ours['stage_4_seconds']:9.2f} {STAGE4_HOURS:13.2f}"
                 f" {STAGE4_HOURS * 3600 / max(ours['stage_4_seconds'], 1e-9):9.0f}x   (Table 5: 10,000 episodes)")
    if ours.get("not_arriving"):
        eps = sum(r["episodes"] for r in ours["repairs"])
        lines.append(f"{'ours certificate':16s} {eps:9,d} {ours['certificate_seconds']:9.2f} {'-':>13}"
                     f" {'':9s}   (checks {ours['check_seconds']:.1f} s; beyond Tables 4 and 5)")
    return "\n".join(lines)


def table_plain_curve(training: dict, records: list[dict]) -> str:
    """Plain Q-learning: one-robot success against the episode budget, per seed."""
    lines = [f"{'episodes':>9} " + " ".join(f"{'seed ' + str(s):>14}" for s in sorted(training)) + "   published"]
    first = min(training)
    for b in PLAIN_CURVE:
        m = f"ql_plain_{b}"
        b = training[first].get(m, {}).get("episodes", b)  # the budget as run (--episode-scale)
        cells = []
        for s in sorted(training):
            rec = next((r for r in records if r.get("seed") == s and r["method"] == m and r["robots"] == 1), None)
            secs = training[s].get(m, {}).get("total_seconds", float("nan"))
            cells.append(f"{_pct(rec['success_rate'] if rec else float('nan'), 5)} ({secs:5.1f} s)")
        pub = {13_950: "85 % (12.38 h)", 27_900: "93 % (23.98 h)"}.get(b, "")
        lines.append(f"{b:9,d} " + " ".join(f"{c:>14}" for c in cells) + f"   {pub}")
    return "\n".join(lines)


def table_7(training: dict, seed: int, n_states_: int) -> str:
    v = training[seed]["ql_cl_tl"]["phase_states_visited"]
    rows = [("Delivery (stage 1)", "stage 1 recognition", "stage 1 augmentation"),
            ("Pick-up (stage 2)", "stage 2 recognition", "stage 2 augmentation"),
            ("Return (stage 3)", None, "stage 3 augmentation"),
            ("Multi-agent (stage 4)", None, "stage 4 fleet")]
    out = [f"{'':24s} {'Recognition':>11} {'Augmentation':>12}"]
    for name, rec, aug in rows:
        out.append(f"{name:24s} {v.get(rec, '-') if rec else '-':>11} {v.get(aug, '-'):>12}")
    out.append(f"state space: {n_states_:,} (published: Delivery 530 / Pick-up 1,590 in the text's"
               " reading, Table 7 swaps the rows; 212 / 106 / 106 Recognition; 7,950 and 381,600 in all)")
    return "\n".join(out)


def table_certificate(training: dict) -> str:
    """The certificate's counts per seed: single-robot states and two-robot encounters that never
    arrive, after each stage's training (before its repair) and at the end."""
    lines = [f"{'seed':>4} {'after stage':>11}  {'single robot: to bay / carry / return (before repair -> after)':62s}"
             f" {'encounters (before -> after)':>28}"]
    for s in sorted(training):
        tr = training[s]["ql_cl_tl"]
        for stage, v in (tr.get("not_arriving") or {}).items():
            b, a = v["before_repair"], v["after_repair"]
            single = (f"{b['to_bay']:5d} / {b['carry']:5d} / {b['return']:5d} -> "
                      f"{a['to_bay']:3d} / {a['carry']:3d} / {a['return']:3d}")
            pairs = f"{b['encounters']:>9} -> {a['encounters']:<9}" if b["encounters"] is not None else "-"
            lines.append(f"{s:4d} {stage:>11}  {single:62s} {pairs:>28}   ({v['repair_episodes']:,} episodes,"
                         f" {v['seconds']:.1f} s)")
        if tr.get("not_arriving"):
            f = tr["not_arriving_final"]
            lines.append(f"{s:4d} {'final':>11}  {f['total']} of {tr['single_robot_states']:,} single-robot states and"
                         f" {f['encounters']} of {tr['encounters']:,} encounters never arrive")
    return "\n".join(lines) if len(lines) > 1 else "(no certificate: --no-certify)"


# ----------------------------------------------------------------------------------------------
# Output


SUMMARY_FIELDS = ["method", "robots", "seed", "runs", "success_rate", "successful_runs", "steps_per_robot",
                  "steps_per_robot_all_runs", "total_steps", "total_steps_all_runs", "efficiency",
                  "efficiency_normalized", "makespan", "total_steps_common", "common_runs", "seconds"]


def write_summary(out: FilePath, records: list[dict], meta: dict, files: RunFiles) -> None:
    """``summary.csv`` (6 significant digits) and ``summary.json``: ``{"meta": ..., "records": [...]}``."""
    buf = io.StringIO()
    fields = SUMMARY_FIELDS + [f"{f}_{s}" for f in AGGREGATED for s in ("mean", "min", "max")]
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for r in records:
        w.writerow({k: (f"{r[k]:.6g}" if isinstance(r.get(k), float) else r.get(k, "")) for k in fields})
    files.add(write_text(out / "summary.csv", buf.getvalue()))
    files.add(write_text(out / "summary.json", json.dumps({"meta": meta, "records": records}, indent=1,
                                                          allow_nan=True) + "\n"))


def write_training(out: FilePath, training: dict, meta: dict, files: RunFiles) -> None:
    curves = {}
    slim = {}
    for s, per in training.items():
        slim[str(s)] = {}
        for m, tr in per.items():
            for k, v in tr["returns"].items():
                curves[f"seed{s}/{m}/{k}"] = np.asarray(v)
            slim[str(s)][m] = {k: v for k, v in tr.items() if k != "returns"}
    files.add(write_text(out / "training.json", json.dumps({"meta": meta, "seeds": slim}, indent=1, allow_nan=True) + "\n"))
    with atomic_output(out / "training_returns.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **curves)
    files.add(out / "training_returns.npz")


def figure_steps(out: FilePath, records: list[dict], seeds: list[int], files: RunFiles) -> None:
    """Success, steps per robot and eq. 3.7's efficiency against the fleet size, every method
    (the mean over the seeds, ours with its min-max band), the published rows dashed."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    several = len(seeds) > 1
    for i, method in enumerate(METHODS):
        if several:
            rows = sorted((r for r in records if "seeds" in r and r["method"] == method), key=lambda r: r["robots"])
            get = lambda r, f: r[f"{f}_mean"]  # noqa: E731
        else:
            rows = sorted((r for r in records if r.get("seed") == seeds[0] and r["method"] == method),
                          key=lambda r: r["robots"])
            get = lambda r, f: r[f]  # noqa: E731
        if not rows:
            continue
        xs = np.array([r["robots"] for r in rows])
        colour, label = f"C{i}", DISPLAY[method]
        if method != "lower_bound":
            axes[0].plot(xs, [100 * get(r, "success_rate") for r in rows], "o-", color=colour, label=label, ms=4)
        if method.startswith("ql_plain"):
            continue  # at the step cap nearly always (left panel): it would flatten the other two
        axes[1].plot(xs, [get(r, "steps_per_robot_all_runs") for r in rows], "o-", color=colour, label=label, ms=4)
        ok = [get(r, "steps_per_robot") for r in rows]
        if method != "lower_bound" and np.isfinite(ok).any():
            axes[1].plot(xs, ok, "x:", color=colour, ms=4)
        axes[2].plot(xs, [get(r, "efficiency_normalized") for r in rows], "o-", color=colour, label=label, ms=4)
        if several and method == "ql_cl_tl":
            for ax, f, k in ((axes[0], "success_rate", 100), (axes[1], "steps_per_robot_all_runs", 1),
                             (axes[2], "efficiency_normalized", 1)):
                ax.fill_between(xs, [k * r[f"{f}_min"] for r in rows], [k * r[f"{f}_max"] for r in rows],
                                color=colour, alpha=0.2, label=f"ours: min to max over {len(seeds)} seeds")
    sizes = list(TABLE_8)
    axes[0].plot(sizes, [v[2] for v in TABLE_8.values()], "k--", label="published (Table 8)")
    axes[1].plot(sizes, [v[0] for v in TABLE_8.values()], "k--", label="published (Table 8)")
    pub = published_efficiency()
    axes[2].plot(list(pub), list(pub.values()), "k--", label="published (eq. 3.7 on Table 8)")
    what = f"mean over {len(seeds)} seeds" if several else f"seed {seeds[0]}"
    axes[0].set(xlabel="robots", ylabel="streams finished (%)", title=f"success, 10 books per stream ({what})")
    axes[1].set(xlabel="robots", ylabel="steps per robot",
                title=f"steps per robot: o all runs (unfinished robots at the {MAX_FLEET_STEPS}-step cap),\n"
                      f"x successful runs (where at least {MIN_SUCCESSFUL_RUNS} succeeded); plain QL left out")
    axes[2].set(xlabel="robots", ylabel="E_i / max over 1-9 robots",
                title="efficiency, eq. 3.7: success x speed-up / total steps\n(each method against its own one-robot steps)")
    for ax in axes:
        ax.legend(fontsize=6.5)
        ax.grid(alpha=0.3)
    save_figure(fig, out / "steps_and_efficiency.png", files, dpi=120)


STAGE_LABELS = {1: "stage 1: delivery", 2: "stage 2: pick-up", 3: "stage 3: return", 4: "stage 4: fleet"}


def figure_training(out: FilePath, tr: dict, files: RunFiles) -> None:
    """Figure 18 (time per curriculum level) and the training return of every episode, one seed."""
    plt = pyplot()
    levels = sorted(tr["levels"] + tr["repairs"], key=lambda r: (r["stage"], r["phase"] == "repair"))  # as they ran
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.6))
    colours = {s: f"C{s - 1}" for s in STAGE_LABELS}
    for k, lv in enumerate(levels):
        repair = lv["phase"] == "repair"
        ax1.bar(k, lv["seconds"] * 1000, color="0.5" if repair else colours[lv["stage"]],
                label="certificate: forced starts" if repair else STAGE_LABELS[lv["stage"]])
    labels = [("X" if lv["phase"] == "repair" else lv["phase"][0].upper()) + str(lv["level"]) for lv in levels]
    ax1.set_xticks(range(len(levels)), labels, rotation=90, fontsize=5)
    ax1.set(ylabel="wall time (ms)", yscale="log",
            title="Figure 18: time per curriculum level", xlabel="level: R = Recognition, A = Augmentation, F = fleet "
            "(Table 5), X = certificate round;\nnumber = curriculum level, 1 nearest the goal to 6 farthest")
    handles, names = ax1.get_legend_handles_labels()
    uniq = dict(zip(names, handles))
    order = [n for n in list(STAGE_LABELS.values()) + ["certificate: forced starts"] if n in uniq]
    ax1.legend([uniq[n] for n in order], order, fontsize=7)
    offset = 0
    returns = tr["returns"]
    seen = set()
    for r, lv in zip(returns.values(), levels):
        r = np.asarray(r)
        if r.size:
            k = max(1, r.size // 20)
            smooth = np.convolve(r, np.ones(k) / k, mode="valid")
            repair = lv["phase"] == "repair"
            label = "certificate: forced starts" if repair else STAGE_LABELS[lv["stage"]]
            ax2.plot(np.arange(offset, offset + smooth.size), smooth, color="0.5" if repair else colours[lv["stage"]],
                     lw=0.7, label=None if label in seen else label)
            seen.add(label)
        offset += r.size
    ax2.set(xlabel="episode (curriculum order)", ylabel="return per robot (moving mean over 5 % of a level)",
            title=f"training return, seed {tr['seed']}")
    handles, names = ax2.get_legend_handles_labels()
    uniq = dict(zip(names, handles))
    ax2.legend([uniq[n] for n in order if n in uniq], [n for n in order if n in uniq], fontsize=7)
    save_figure(fig, out / "training.png", files, dpi=120)


def figure_plain(out: FilePath, training: dict, records: list[dict], files: RunFiles) -> None:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for s in sorted(training):
        xs, ys = [], []
        for b in PLAIN_CURVE:
            rec = next((r for r in records if r.get("seed") == s and r["method"] == f"ql_plain_{b}" and r["robots"] == 1),
                       None)
            xs.append(training[s].get(f"ql_plain_{b}", {}).get("episodes", np.nan))
            ys.append(100 * rec["success_rate"] if rec else np.nan)
        ax.plot(xs, ys, "o-", ms=4, label=f"plain Q-learning, seed {s}")
    ax.plot([13_950, 27_900], [85, 93], "ks", label="published (Table 6)")
    ax.set(xlabel="training episodes", ylabel="one-robot streams finished (%)",
           title="plain Q-learning: Table 6's budgets do not reproduce its success here")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    save_figure(fig, out / "plain_ql.png", files, dpi=120)


# ----------------------------------------------------------------------------------------------
# MuJoCo


def _ours_table(args, seed: int):
    path = args.out / "tables" / f"seed_{seed:02d}.npz"
    try:
        return train.load_fleet_q(path, args.library_map)[0]
    except ValueError:
        say(f"{path}: not there or not readable; training the table again for MuJoCo")
        return train.train_curriculum(args.library_map, train_config(args), seed).q


def mujoco_outputs(args, files: RunFiles) -> None:
    try:
        from qlmujoco.fleet import sim
    except ImportError as exc:
        raise SystemExit(f"--video / --simulate need qlmujoco.fleet.sim, the MuJoCo side ({exc})") from None
    library, seed = args.library_map, args.seeds[0]
    q = _ours_table(args, seed)

    def runs_of(n, k=None):
        return [executor.run_policy(library, q, t, handover=args.handover)
                for t in tasks.evaluation_tasks(library, n, k or args.runs, args.books, seed)]

    if args.video is not None:
        runs = runs_of(3, 5)
        run = next((r for r in runs if r.success), runs[0])
        info = sim.render_fleet_video(library, run, args.video)
        print(f"video: {args.video} ({info.get('frames', '?')} frames, {info.get('time_s', float('nan')):.1f} s simulated,"
              f" {info.get('robot_contacts', '?')} robot-robot contacts)")
    if args.simulate:
        rows = []
        for n in args.robots:
            runs = runs_of(n)
            rng = np.random.default_rng([seed, n, 2])
            finished = [i for i, r in enumerate(runs) if r.success]  # a grid run that failed has nothing to drive to its end
            pick = sorted(rng.choice(finished, size=min(args.sim_runs, len(finished)), replace=False)) if finished else []
            for k in pick:
                res = sim.simulate_fleet(library, runs[int(k)])
                res.pop("trajectory", None)
                rows.append({"robots": n, "run": int(k), **res})
        files.add(write_text(args.out / "simulate.json", json.dumps(rows, indent=1, allow_nan=True) + "\n"))
        print(f"{'robots':>6} {'runs':>4} {'physical success':>16} {'time (s)':>9} {'energy (J)':>10} {'robot contacts':>14}")
        for n in args.robots:
            rs = [r for r in rows if r["robots"] == n]
            if not rs:
                continue
            energy_key = "battery_energy_j" if "battery_energy_j" in rs[0] else "mechanical_energy_j"
            ok = [r for r in rs if r["success"]]  # time and energy: means over the physically successful runs
            energy = float(np.mean([np.sum(r[energy_key]) for r in ok])) if ok else float("nan")
            time_s = float(np.mean([r["time_s"] for r in ok])) if ok else float("nan")
            print(f"{n:6d} {len(rs):4d} {np.mean([r['success'] for r in rs]):15.0%} {time_s:9.1f}"
                  f" {energy:10.1f} {np.mean([r['robot_contacts'] for r in rs]):14.1f}   ({energy_key}, fleet total;"
                  f" time and energy over {len(ok)} successful runs)")


# ----------------------------------------------------------------------------------------------


def main(argv=None) -> dict:
    """The study; exits 2 on a bad option, 130 on Ctrl-C (the finished jobs stay in OUT/runs.jsonl
    for --resume). The backend is joined before the output folder is touched."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    load_start = describe_load()
    with study_run(args, [STORE] + [f"tables/seed_{s:02d}.npz" for s in args.seeds]) as files:
        return run_study(args, files, t_start, load_start)


def run_study(args, files: RunFiles, t_start: float, load_start: str) -> dict:
    library = args.library_map
    say(f"{library.name}: {n_states(library):,} states; seeds {args.seeds}; {args.runs} streams of {args.books} books"
        f" per fleet size {args.robots}; hand-over: {args.handover} ({load_start})")
    say("preparing the fleet's compiled kernels ...")
    compile_s = train.warm_up(library)
    say(f"  ready in {compile_s:.1f} s")
    job_tasks = job_list(args)
    keys = [_key(t, library) for t in job_tasks]
    results = compute(keys, job_tasks, _job, args.out / STORE, resume=args.resume, required=("kind",),
                      backend=args.backend, jobs=args.jobs, address=args.address, progress=_Bar(), what="jobs")
    keep_only(args.out / STORE, keys)  # the store now holds this run's records and no others
    files.add(args.out / STORE)
    for s in args.seeds:
        if (args.out / "tables" / f"seed_{s:02d}.npz").exists():
            files.add(args.out / "tables" / f"seed_{s:02d}.npz")
    records, training = build_records(args, results)
    evaluation_s = time.perf_counter() - t_start
    meta = {"study": "library_multiagent", "library": library.name, "seeds": args.seeds, "runs": args.runs,
            "books": args.books, "robots": args.robots,
            "handover": args.handover, "centralized_follow": args.centralized_follow,
            "config": train_config(args).to_dict(), "compile_seconds": compile_s,
            "jobs": args.jobs, "backend": args.backend, "resumed": args.resume, "load_at_start": load_start,
            "n_states": n_states(library), "run_time_s": time.perf_counter() - t_start,
            "certificate": {str(sd): training[sd]["ql_cl_tl"].get("not_arriving_final") for sd in args.seeds},
            "training_seconds": {str(sd): training[sd]["ql_cl_tl"]["total_seconds"] for sd in args.seeds}}
    write_summary(args.out, records, meta, files)
    write_training(args.out, training, meta, files)
    figure_steps(args.out, records, args.seeds, files)
    figure_training(args.out, training[args.seeds[0]]["ql_cl_tl"], files)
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
    if not args.no_centralized:
        for s in args.seeds[:1]:
            print(f"\nTotal steps on the runs ours, prioritized and CBS all finished (seed {s}):")
            print(table_common(records, s))
    print("\nThe convergence certificate (train.RULES 10): states and encounters whose greedy policy never arrives:")
    print(table_certificate(training))
    for s in args.seeds[:1]:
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
