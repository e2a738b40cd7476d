"""The fleet study's jobs (`qlmujoco.store.compute`): each a top-level function of a
JSON-serialisable task with one record as its result, and the list of a run's jobs
(`library_multiagent`). A job trains a table and evaluates it at every fleet size, serves a block
of streams with a centralized planner, or computes the lower bound."""

from __future__ import annotations

import hashlib
import json
import sys
import time

import numpy as np

from qlmujoco.fleet import allocation, bound, centralized, curriculum, executor, lifelong, lifts, table, tasks, train
from qlmujoco.fleet.lifelong import LIFELONG
from qlmujoco.fleet.layout import parse_library
from qlmujoco.fleet.rules import MAX_FLEET_STEPS, Rewards

from .library_multiagent_methods import CHUNK_RUNS, LEARNED, PLAIN_CURVE, cbs_name


AUTHORS_FLEET_LEVELS = ((2, 4, 5000), (3, 6, 3000), (4, 8, 2000))
"""Stage 4 in the authors' ``training.py``: Table 5's robots and epochs with 4, 6 and 8 books."""


def train_config(args) -> train.TrainConfig:
    return train.TrainConfig(gamma=args.gamma, rewards=Rewards(n_cells=args.n_cells), episode_scale=args.episode_scale,
                             fleet_scale=args.fleet_scale, certify=not args.no_certify,
                             encounter_sample=args.encounter_sample,
                             fleet_levels=AUTHORS_FLEET_LEVELS if args.stage4_books == "authors" else train.FLEET_LEVELS,
                             delivery_bootstrap="return" if args.delivery_bootstrap == "authors" else "next_book",
                             distance=args.distance)


def _runs_record(runs: list, max_steps: int, livelocks: bool = False) -> dict:
    """Per-run lists of a block of `executor.FleetRun`: success, steps per robot (a robot that had
    not finished when the run ended counts ``max_steps``), total steps, makespan, why it failed;
    with ``livelocks`` (runs of the greedy fleet, `executor.run_policy`) whether a livelock was
    detected and the escape steps taken."""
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
            "failure": [r.failure.split(":")[0] for r in runs], "delivered": [int(r.books_delivered) for r in runs],
            **({"livelock": [bool(r.livelocks) for r in runs], "escapes": [int(r.escapes) for r in runs]}
               if livelocks else {})}


def eval_tasks(library, task: dict, n: int, n_runs: int | None = None) -> list:
    """The evaluation streams of a job: its training seed's, or those of ``task["eval_seed"]``
    (`tasks.evaluation_tasks`), with ``task["bay_order"]`` (default uniform), the books handed out
    by ``task["allocation"]`` (default queue; `qlmujoco.fleet.allocation`)."""
    streams = tasks.evaluation_tasks(library, n, task["runs"] if n_runs is None else n_runs, task["books"],
                                     task["seed"], eval_seed=task.get("eval_seed"),
                                     bay_order=task.get("bay_order", "uniform"))
    rule = task.get("allocation", "queue")
    return streams if rule == "queue" else [allocation.allocate(library, t, rule) for t in streams]


ESCAPE_PROBABILITY = 0.5
"""The escape rule's probability that a robot leaves its greedy action in an escape step
(`kernels.policy_episode`; a design choice, measured against no rule on the same streams)."""


def escape_seed(task: dict, run: int, n: int) -> int:
    """The escape rule's random stream of run ``run`` with ``n`` robots (its streams' seed)."""
    s = task["seed"] if task.get("eval_seed") is None else task["eval_seed"]
    return int(np.random.SeedSequence([s, run, n, 7]).generate_state(1, np.uint64)[0])


def evaluate(library, q, task: dict, rewards, escape: float = 0.0) -> dict:
    """`_runs_record` of the greedy fleet of table ``q`` on the job's streams at every fleet size."""
    fleet = {}
    times = lifts.LiftTimes(**task["lifts"]) if task.get("lifts") else None  # --lifts resource
    for n in task["robots"]:
        if times is not None:
            runs = [lifts.run_policy_lifts(library, q, t, times, handover=task["handover"]).run
                    for t in eval_tasks(library, task, n)]
            fleet[str(n)] = _runs_record(runs, MAX_FLEET_STEPS, livelocks=True)
            continue
        runs = [executor.run_policy(library, q, t, rewards=rewards, handover=task["handover"], escape=escape,
                                    escape_seed=escape_seed(task, k, n) if escape else 0)
                for k, t in enumerate(eval_tasks(library, task, n))]
        fleet[str(n)] = _runs_record(runs, MAX_FLEET_STEPS, livelocks=True)
    return fleet


def job(task: dict) -> dict:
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
        cur = curriculum.make_curriculum(task.get("curriculum", "table"), library, config.fleet_levels)
        result = train.train_curriculum(library, config, task["seed"], curriculum=cur)
    elif task["method"].startswith("ql_plain_fleet"):
        result = train.train_plain_fleet(library, config.episodes(task["budget"]), config, task["seed"])
    else:
        result = train.train_plain(library, config.episodes(task["budget"]), config, task["seed"])
    wall = time.perf_counter() - t0
    if task.get("table_path"):
        table.save_fleet_table(result, task["table_path"])
    out = {"kind": "learned", "method": task["method"], "seed": task["seed"], "training": training_record(result, wall),
           "fleet": evaluate(library, result.q, task, config.rewards),
           "table_sha256": hashlib.sha256(result.q.tobytes()).hexdigest()}
    if task.get("escape"):
        out["fleet_escape"] = evaluate(library, result.q, task, config.rewards, escape=task["escape"])
    return out


def _planned_job(library, task: dict) -> dict:
    all_tasks = eval_tasks(library, task, task["robots"], task["first_run"] + task["n_runs"])[task["first_run"]:]
    if task["method"] in LIFELONG:
        return _lifelong_job(library, task, all_tasks)
    out = [centralized.run_centralized_detailed(library, t, task["robots"], task["method"], budget_s=None,
                                                max_nodes=task["cbs_nodes"], handover=task["handover"],
                                                follow=task["follow"])
           for t in all_tasks]
    rec = _runs_record([o.run for o in out], MAX_FLEET_STEPS)
    rec.update({"kind": "planned", "method": task.get("name", task["method"]), "seed": task["seed"],
                "robots": task["robots"], "cbs_budget": task["cbs_nodes"],
                "first_run": task["first_run"], "seconds": float(sum(o.stats.seconds for o in out)),
                "cbs_calls": int(sum(o.stats.cbs_calls for o in out)),
                "cbs_fallbacks": int(sum(o.stats.cbs_fallbacks for o in out))})
    return rec


def _lifelong_job(library, task: dict, all_tasks: list) -> dict:
    """A block of runs of a lifelong planner (`qlmujoco.fleet.lifelong`), each seeded by its run; a
    learned one (`lifelong.FLOOR_STATE`) with the table of the job's training seed (``table``:
    `lifelong.table_record`) and its back-off moves (``escapes``)."""
    s = task["seed"] if task.get("eval_seed") is None else task["eval_seed"]
    out = [lifelong.run_lifelong(library, t, task["robots"], task["method"], handover=task["handover"],
                                 train_seed=task["seed"],
                                 seed=int(np.random.SeedSequence([s, task["first_run"] + k, task["robots"], 9])
                                          .generate_state(1)[0]))
           for k, t in enumerate(all_tasks)]
    rec = _runs_record([run for run, _ in out], MAX_FLEET_STEPS)
    rec.update({"kind": "planned", "method": task["method"], "seed": task["seed"], "robots": task["robots"],
                "cbs_budget": None, "first_run": task["first_run"], "seconds": float(sum(st.seconds for _, st in out)),
                "cbs_calls": 0, "cbs_fallbacks": 0, "planner_steps": int(sum(st.steps for _, st in out)),
                "planner_fallbacks": int(sum(st.fallbacks for _, st in out)),
                "planner_timeouts": int(sum(st.timeouts for _, st in out))})
    if task["method"] in lifelong.FLOOR_STATE:
        rec.update(table=lifelong.table_record(library, task["method"], task["seed"]),
                   escapes=[int(st.escapes) for _, st in out])
    return rec


def _bound_job(library, task: dict) -> dict:
    ts = eval_tasks(library, task, task["robots"])
    return {"kind": "bound", "seed": task["seed"], "robots": task["robots"],
            "totals": [float(bound.lower_bound(library, t)) for t in ts]}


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
        "curriculum": result.curriculum.summary() if result.curriculum is not None else None,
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


def job_key(task: dict, library) -> str:
    content = {k: v for k, v in task.items() if k not in ("library_text", "table_path")}
    content["library"] = library.content_hash
    return "fleet-v1-" + hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:32]


def job_list(args) -> list[dict]:
    """Every job of the study, longest first (so that the workers finish together)."""
    lib = args.library_map
    base = {"library_text": lib.to_text(), "library_name": lib.name, "books": args.books, "handover": args.handover}
    # options at their defaults stay out of the jobs, so that the default run's job keys do not change
    if args.eval_seed is not None:
        base["eval_seed"] = args.eval_seed
    if args.bay_order != "uniform":
        base["bay_order"] = args.bay_order
    if getattr(args, "allocation", "queue") != "queue":
        base["allocation"] = args.allocation
    if getattr(args, "lift_times", None) is not None:
        base["lifts"] = args.lift_times.to_dict()
    config = train_config(args).to_dict()
    out = []
    for s in args.seeds if not getattr(args, "no_learned", False) else ():
        # the default curriculum stays out of the job, so that the default run's job keys do not change
        cur = {"curriculum": args.curriculum} if getattr(args, "curriculum", "table") != "table" else {}
        out.append({**base, **cur, "kind": "learned", "method": "ql_cl_tl", "seed": s, "config": config,
                    "robots": args.robots, "runs": args.runs,
                    "table_path": str(args.out / "tables" / f"seed_{s:02d}.npz"),
                    **({"escape": ESCAPE_PROBABILITY} if args.livelock_rule == "escape" else {})})
    for s in args.seeds if not args.no_plain else ():
        for budget in PLAIN_CURVE:
            robots = args.robots if f"ql_plain_{budget}" in LEARNED else [n for n in args.robots if n == 1]
            out.append({**base, "kind": "learned", "method": f"ql_plain_{budget}", "seed": s, "budget": budget,
                        "config": config, "robots": robots or [1], "runs": args.runs})
    if not args.no_centralized:
        chosen = getattr(args, "centralized", ["prioritized", "cbs"])
        planners = ([("cbs", b) for b in args.cbs_budgets] if "cbs" in chosen else []) + [
            (m, None) for m in chosen if m != "cbs"]
        for n in sorted(args.robots, reverse=True):
            for method, budget in planners:
                for s in args.seeds:
                    for first in range(0, args.runs, CHUNK_RUNS):
                        extra = {"name": cbs_name(budget)} if method == "cbs" and cbs_name(budget) != "cbs" else {}
                        out.append({**base, "kind": "planned", "method": method, "seed": s, "robots": n,
                                    "first_run": first, "n_runs": min(CHUNK_RUNS, args.runs - first),
                                    "cbs_nodes": budget, "follow": args.centralized_follow, **extra})
    for s in args.seeds:
        for n in args.robots:
            out.append({**base, "kind": "bound", "seed": s, "robots": n, "runs": args.runs})
    return out


class ProgressBar:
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
