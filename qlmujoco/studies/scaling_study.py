"""How far tabular Q-learning scales: the complexity study the dissertation promises (section 2.2.4).

    python -m experiments.scaling_study [--quick] [--jobs N] [--resume] [--backend ray]

Section 2.2.4: "an NP-Hardness analysis will be conducted by varying map dimensions while
maintaining a constant number of objectives. Conversely, with a fixed map size, the impact of
increasing the number of objectives on the solution time will also be assessed." Three sweeps of
seeded warehouse layouts (`qlmujoco.layouts`), several seeds each:

* ``size``: square maps from 10 x 10 to 200 x 200 cells, 4 targets;
* ``targets``: one map size (20 x 20), 1 to 8 targets;
* ``many``: the same map size with 8 to 32 targets, past the tabular method: the many-target
  planner (`qlmujoco.tour`: exact programme up to 16 targets, OR-Tools routing beyond) against
  the greedy baselines.

Per instance (``size`` and ``targets``): states and MDP bytes; Q-learning trained with Algorithm
2's exploring starts and convergence checks until a check finds every state converged, or the
episode budget (``--max-episodes``) runs out: episodes, environment steps and wall time; QL's
success and its cost gap to the exact optimum from every start (free cell x 4 headings; the
greedy policy followed from every state at once, `qlearning.greedy_outcomes`); the exact optimum's
time (`exact.optimal_costs`, one backward pass for every start); the many-target planner's and the
greedy Dijkstra, A* and BFS baselines' gaps on a seeded sample of starts.

Training settings, and why. The dissertation's hyper-parameters (alpha 0.1, gamma 0.99) and
epsilon schedule (1 to 0.1 over 50,000 episodes, eq. 2.7), held at 0.1 after, so that the
schedule does not change with the budget. Checks every 1,000 episodes instead of 5,000 (a 10 x 10
map converges within 5,000), and past 20,000 episodes every 5 % of the episodes done: the study
measures when training converges, to that resolution, without checks dominating long runs. Step cap: twice the largest optimal tour cost from any start, in forward moves (at least
the dissertation's 200), so that the cap never decides convergence. A seed is converged when a
check finds every valid state's greedy rollout complete (Algorithm 2's test), not only the starts.

Outputs in ``--out`` (default ``results/scaling_study/``): ``instances.jsonl`` (the record store
``--resume`` continues; `qlmujoco.store.compute`), ``instances.csv``, ``summary.json``
(``records``, ``fits``, ``answer``, ``meta``), and the figures ``scaling_size.png``,
``scaling_targets.png``, ``many_targets.png``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import OneLineParser, add_run_options, check_run_options, draw_figures, load_average, pyplot, save_figure, \
    study_run
from qlmujoco import __version__
from qlmujoco.cli import RunFiles, say
from qlmujoco.fits import fit_exponential, fit_power_law
from qlmujoco.layouts import WarehouseParams, warehouse_layout
from qlmujoco.report import write_csv, write_json
from qlmujoco.store import compute, keep_only

DEFAULT_SIZES = (10, 14, 20, 28, 40, 56, 80, 113, 200)
DEFAULT_TARGETS = (1, 2, 3, 4, 5, 6, 7, 8)
DEFAULT_MANY = (8, 10, 12, 14, 16, 20, 24, 32)
QUICK = {"sizes": (10, 14, 20, 28, 40), "targets": (1, 2, 3, 4, 5), "many": (8, 12, 16, 20), "seeds": 2,
         "max_episodes": 400_000, "greedy_starts": 20, "tour_starts": 5}
SIZE_TARGETS = 4
TARGET_MAP = 20
DEFAULT_MAX_EPISODES = 1_000_000
CHECK_EVERY = 1_000
CHECK_GROWTH = 0.05
"""Checks every 1,000 episodes until 20,000, then every 5 % of the episodes done (rounded down to
thousands): a check classifies every state (0.3 s at 200 x 200), so a fixed interval would make
checking, not learning, the cost of a long run."""
VI_MAX_STATES = 300_000
"""Largest MDP on which value iteration gives the gap of the exact discounted optimum's greedy
policy (``vi_gap_pct``): the part of QL's gap that the discount, not learning, explains."""
SETTLE_FACTOR = 2
"""After converging at E episodes, training goes on to SETTLE_FACTOR * E (within the budget) and
the success and gap are measured again: at the first passing check the greedy policy completes
every tour but its Q-values are still far from their fixed point."""
EPSILON_DECAY_EPISODES = 50_000
STUDY_MODULES = ("grid", "mdp", "qlearning", "exact", "layouts", "tour", "search", "planners", "path", "metrics")
RECORD_FIELDS = ("sweep", "rows", "cols", "cells", "free_cells", "targets", "seed", "states", "mdp_bytes", "episodes",
                 "steps", "train_seconds", "check_seconds", "converged", "success_rate", "gap_pct",
                 "share_optimal_all", "gap_pct_at_convergence", "vi_gap_pct", "exact_seconds", "max_steps", "greedy_gap_pct", "tour_gap_pct",
                 "tour_prepare_seconds", "tour_plan_ms", "routing_gap_pct", "routing_plan_ms", "ql_left_out")
CSV_FIELDS = RECORD_FIELDS[:-1] + ("dijkstra_gap_pct", "astar_gap_pct", "bfs_gap_pct", "ql_left_out")


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("scaling_study"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help=f"a few minutes: sizes {QUICK['sizes']}, targets {QUICK['targets']}, many {QUICK['many']}, "
                    f"{QUICK['seeds']} seeds, a budget of {QUICK['max_episodes']:,} episodes")
    ap.add_argument("--sizes", type=int, nargs="+", default=None, help=f"map sides (default {DEFAULT_SIZES})")
    ap.add_argument("--targets", type=int, nargs="+", default=None,
                    help=f"target counts of the targets sweep (default {DEFAULT_TARGETS})")
    ap.add_argument("--many", type=int, nargs="+", default=None,
                    help=f"target counts of the many-target sweep, QL left out (default {DEFAULT_MANY})")
    ap.add_argument("--target-map", type=int, default=TARGET_MAP, help=f"side of the targets sweeps' map ({TARGET_MAP})")
    ap.add_argument("--seeds", type=int, default=None, help="layout and training seeds per point (default 3)")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first instance of each point (default 0)")
    ap.add_argument("--max-episodes", type=int, default=None,
                    help=f"episode budget of one training run (default {DEFAULT_MAX_EPISODES:,})")
    ap.add_argument("--memory-budget-gb", type=float, default=4.0,
                    help="largest MDP (tables, build temporaries, one Q-table) to build, GB (default 4)")
    ap.add_argument("--greedy-starts", type=int, default=None, help="sampled starts for the greedy baselines (100)")
    ap.add_argument("--tour-starts", type=int, default=None, help="sampled starts for the many-target planner (10)")
    ap.add_argument("--routing-solutions", type=int, default=100,
                    help="solutions the routing solver goes through per plan (default 100, tour.ROUTING_SOLUTION_LIMIT)")
    add_run_options(ap, "keep the instances in OUT/instances.jsonl, run the others")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "scaling_study", help="output folder")
    args = ap.parse_args(argv)
    preset = QUICK if args.quick else {"sizes": DEFAULT_SIZES, "targets": DEFAULT_TARGETS, "many": DEFAULT_MANY,
                                       "seeds": 3, "max_episodes": DEFAULT_MAX_EPISODES, "greedy_starts": 100,
                                       "tour_starts": 10}
    for name in preset:
        if getattr(args, name) is None:
            setattr(args, name, preset[name])
    checks = {"--sizes": all(n >= 4 for n in args.sizes), "--targets": all(1 <= k <= 16 for k in args.targets),
              "--many": all(k >= 1 for k in args.many), "--target-map": args.target_map >= 4,
              "--seeds": args.seeds >= 1, "--first-seed": args.first_seed >= 0, "--max-episodes": args.max_episodes >= 1,
              "--memory-budget-gb": args.memory_budget_gb > 0, "--greedy-starts": args.greedy_starts >= 1,
              "--tour-starts": args.tour_starts >= 1, "--routing-solutions": args.routing_solutions >= 1}
    ranges = {"--sizes": "at least 4", "--targets": "1 to 16", "--many": "at least 1", "--target-map": "at least 4",
              "--seeds": "at least 1", "--first-seed": "non-negative", "--max-episodes": "at least 1",
              "--memory-budget-gb": "positive", "--greedy-starts": "at least 1", "--tour-starts": "at least 1",
              "--routing-solutions": "at least 1"}
    for option, ok in checks.items():
        if not ok:
            ap.error(f"{option} must be {ranges[option]}, got {getattr(args, option[2:].replace('-', '_'))}")
    check_run_options(ap, args)
    return args


# ----------------------------------------------------------------------------------------------
# Instances


def instance_tasks(args) -> list[dict]:
    """One task per (sweep, size, targets, seed), the largest first (the pool then ends evenly)."""
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    common = {"max_episodes": args.max_episodes, "memory_budget": args.memory_budget_gb * 1e9,
              "greedy_starts": args.greedy_starts, "tour_starts": args.tour_starts,
              "routing_solutions": args.routing_solutions, "params": asdict(WarehouseParams())}
    tasks = [{"sweep": "size", "rows": n, "cols": n, "targets": SIZE_TARGETS, "seed": s, **common}
             for n in args.sizes for s in seeds]
    tasks += [{"sweep": "targets", "rows": args.target_map, "cols": args.target_map, "targets": k, "seed": s, **common}
              for k in args.targets for s in seeds]
    tasks += [{"sweep": "many", "rows": args.target_map, "cols": args.target_map, "targets": k, "seed": s, **common}
              for k in args.many for s in seeds]
    return sorted(tasks, key=lambda t: -(t["rows"] * t["cols"] * 2.0 ** min(t["targets"], 16) if t["sweep"] != "many"
                                         else 0))


def _code_hash() -> str:
    root = FilePath(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for f in [root / f"{m}.py" for m in STUDY_MODULES] + [FilePath(__file__)]:
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def task_key(task: dict, code: str) -> str:
    return hashlib.sha256(json.dumps([code, task], sort_keys=True).encode()).hexdigest()[:24]


def _nan_record(task: dict) -> dict:
    return {k: None for k in RECORD_FIELDS} | {"sweep": task["sweep"], "rows": task["rows"], "cols": task["cols"],
                                               "cells": task["rows"] * task["cols"], "targets": task["targets"],
                                               "seed": task["seed"], "converged": False, "greedy_gap_pct": {}}


def _sample(n_total: int, n: int, seed: int) -> np.ndarray:
    return np.sort(np.random.default_rng(seed).choice(n_total, size=min(n, n_total), replace=False))


def _gap_pct(cost: np.ndarray, reference: np.ndarray) -> float:
    """Mean 100 * (cost - reference) / reference over the finite pairs with reference > 0."""
    keep = np.isfinite(cost) & np.isfinite(reference) & (reference > 0)
    return float(np.mean(100 * (cost[keep] - reference[keep]) / reference[keep])) if keep.any() else math.nan


_WARM = []


def _warm_up() -> None:
    """Compile or load every kernel an instance runs, once per process, so timings leave it out."""
    if _WARM:
        return
    from qlmujoco.exact import optimal_costs
    from qlmujoco.mdp import build_mdp
    from qlmujoco.path import Pose
    from qlmujoco.planners import planners_for
    from qlmujoco.qlearning import QLearningConfig, greedy_outcomes, train
    from qlmujoco.tour import plan_tour, prepare_tour

    grid_map = warehouse_layout(8, 8, 2, 0)
    mdp = build_mdp(grid_map)
    optimal_costs(mdp)
    q = train(mdp, QLearningConfig(episodes=20, check_every=10), seed=0, on_check=lambda *a: False).q
    greedy_outcomes(mdp, q, with_cost=True)
    start = Pose(*grid_map.free_cells[0], 0)
    for plan in planners_for(mdp, q, 50).values():
        plan(start)
    plan_tour(prepare_tour(grid_map, mdp.weights, "exact"), start)
    _WARM.append(True)


def measure_instance(task: dict) -> dict:
    """One instance of the study: every figure of its record (`RECORD_FIELDS`). Runs in a worker."""
    from qlmujoco.evaluate import all_start_poses
    from qlmujoco.mdp import build_mdp, check_mdp_size, estimate_mdp_bytes, n_states_of

    _warm_up()
    grid_map = warehouse_layout(task["rows"], task["cols"], task["targets"], task["seed"],
                                WarehouseParams(**task["params"]))
    rec = _nan_record(task)
    rec.update(free_cells=len(grid_map.free_cells), states=n_states_of(grid_map),
               peak_bytes=estimate_mdp_bytes(grid_map))
    starts = all_start_poses(grid_map)
    reference = None
    if task["sweep"] == "many":
        rec["ql_left_out"] = "the many-target sweep leaves QL and the MDP optimum out (the tour planner's exact " \
                             "programme is the reference up to 16 targets)"
    else:
        try:
            check_mdp_size(grid_map, task["memory_budget"])
        except ValueError as exc:
            rec["ql_left_out"] = str(exc)
        else:
            reference = _measure_ql(grid_map, build_mdp(grid_map), task, rec)
    _measure_planners(grid_map, starts, reference, task, rec)
    return {k: _finite_or_none(v) for k, v in rec.items()}


def _finite_or_none(value):
    """JSON has no NaN or infinity: a figure that could not be measured is null."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def _measure_ql(grid_map, mdp, task: dict, rec: dict) -> np.ndarray:
    """QL and the exact optimum on ``mdp``; fills ``rec``; returns the optimal cost of every start."""
    from qlmujoco.exact import optimal_costs
    from qlmujoco.qlearning import QLearningConfig, train

    rec["mdp_bytes"] = int(sum(a.nbytes for a in (mdp.next_state, mdp.reward, mdp.collision, mdp.terminal, mdp.valid)))
    t0 = time.perf_counter()
    costs = optimal_costs(mdp)
    rec["exact_seconds"] = time.perf_counter() - t0
    starts = mdp.evaluation_starts()
    optimal = costs[starts]
    finite = optimal[np.isfinite(optimal)]
    max_steps = max(200, int(math.ceil(2 * finite.max() / mdp.weights.forward_cost))) if finite.size else 200
    config = QLearningConfig(episodes=task["max_episodes"], check_every=CHECK_EVERY, max_steps=max_steps,
                             epsilon_decay_episodes=EPSILON_DECAY_EPISODES, check_growth=CHECK_GROWTH)
    at = {}

    def on_check(episodes: int, count: int, q: np.ndarray) -> bool:
        if count == 0 and "episodes" not in at:
            at["episodes"], at["seconds"] = episodes, time.perf_counter() - t0
            at["gap"] = _ql_quality(mdp, q, starts, optimal, max_steps)
        return "episodes" in at and episodes >= SETTLE_FACTOR * at["episodes"]

    t0 = time.perf_counter()
    result = train(mdp, config, seed=task["seed"], on_check=on_check)
    seconds = time.perf_counter() - t0
    final = _ql_quality(mdp, result.q, starts, optimal, max_steps)
    converged = "episodes" in at
    rec.update(max_steps=max_steps, episodes=at.get("episodes", result.episodes_run),
               train_seconds=at.get("seconds", seconds), converged=converged,
               steps=int(result.lengths[:at.get("episodes", result.episodes_run)].sum(dtype=np.int64)),
               check_seconds=result.check_seconds * at.get("episodes", result.episodes_run) / result.episodes_run,
               not_converged_at_end=result.checks[-1][1] if result.checks else None,
               settled_episodes=result.episodes_run if converged else None,
               settled_seconds=seconds if converged else None, **final)
    if converged:
        rec.update({f"{k}_at_convergence": v for k, v in at["gap"].items()})
    if rec["states"] <= VI_MAX_STATES:
        from qlmujoco.exact import value_iteration

        q_star = value_iteration(mdp, config.gamma, tol=1e-6)
        rec["vi_gap_pct"] = _ql_quality(mdp, q_star, starts, optimal, max_steps)["gap_pct"]
    return optimal


def _ql_quality(mdp, q: np.ndarray, starts: np.ndarray, optimal: np.ndarray, max_steps: int) -> dict:
    """QL's success from every start, its gap over the successful ones, and the share of every
    start where it is optimal."""
    from qlmujoco.qlearning import greedy_outcomes

    steps, cost = greedy_outcomes(mdp, q, with_cost=True)
    ok = (steps[starts] >= 0) & (steps[starts] <= max_steps)
    ql_cost = np.where(ok, cost[starts], np.inf)
    return {"success_rate": float(ok.mean()), "gap_pct": _gap_pct(ql_cost, optimal),
            "share_optimal_all": float(np.mean(ok & np.isclose(ql_cost, optimal)))}


def _measure_planners(grid_map, starts, reference, task: dict, rec: dict) -> None:
    """The greedy baselines, the tour planner (exact programme) and the routing solver on seeded
    samples of ``starts``; gaps against ``reference`` (the MDP optimum of every start) or, without
    it, against the tour planner's exact programme."""
    from qlmujoco.metrics import path_metrics
    from qlmujoco.mdp import RewardWeights
    from qlmujoco.planners import plan_greedy
    from qlmujoco.tour import MAX_EXACT_TARGETS, prepare_tour, routing_available

    weights = RewardWeights.preset("lars2023")
    pick = _sample(len(starts), task["tour_starts"], task["seed"] + 1)
    greedy_pick = np.union1d(pick, _sample(len(starts), task["greedy_starts"], task["seed"] + 2))

    def costs(plan, chosen):
        out, seconds = [], []
        for i in chosen:
            t0 = time.perf_counter()
            path = plan(starts[i])
            seconds.append(time.perf_counter() - t0)
            out.append(path_metrics(path, grid_map.cell_size, weights).cost if path.success else math.inf)
        return np.array(out), 1e3 * float(np.median(seconds))

    tour_ref = None
    if grid_map.n_targets <= MAX_EXACT_TARGETS:
        t0 = time.perf_counter()
        exact = prepare_tour(grid_map, weights, "exact")
        rec["tour_prepare_seconds"] = time.perf_counter() - t0
        tour_cost, rec["tour_plan_ms"] = costs(exact, pick)
        if reference is not None:
            rec["tour_gap_pct"] = _gap_pct(tour_cost, reference[pick])
        else:
            extra = np.setdiff1d(greedy_pick, pick)
            tour_ref = dict(zip(pick.tolist(), tour_cost)) | dict(zip(extra.tolist(), costs(exact, extra)[0]))

    def ref_of(chosen):
        if reference is not None:
            return reference[chosen]
        return np.array([tour_ref[i] for i in chosen.tolist()]) if tour_ref is not None else None

    if routing_available():
        routing = prepare_tour(grid_map, weights, "routing", solution_limit=task["routing_solutions"])
        routing_cost, rec["routing_plan_ms"] = costs(routing, pick)
        base = ref_of(pick)
        if base is not None:
            rec["routing_gap_pct"] = _gap_pct(routing_cost, base)
        routing_ref = dict(zip(pick.tolist(), routing_cost))
    base = ref_of(greedy_pick)
    for search in ("dijkstra", "astar", "bfs"):
        greedy_cost, _ = costs(lambda s, search=search: plan_greedy(grid_map, s, search), greedy_pick)
        if base is not None:
            rec["greedy_gap_pct"][search] = _gap_pct(greedy_cost, base)
        elif routing_available():
            # No exact reference past 16 targets: the gap to the routing solver's tours on its starts.
            mine = dict(zip(greedy_pick.tolist(), greedy_cost))
            shared = [i for i in pick.tolist() if i in mine]
            rec["greedy_gap_pct"][search] = _gap_pct(np.array([mine[i] for i in shared]),
                                                     np.array([routing_ref[i] for i in shared]))
    rec["gap_reference"] = ("the MDP optimum" if reference is not None else
                            "the tour planner's exact programme" if tour_ref is not None else
                            "the routing solver (no exact reference beyond 16 targets)")


# ----------------------------------------------------------------------------------------------
# Fits and the answer


def _mean(values) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


def fit_sweeps(records: list[dict]) -> dict:
    """Growth of states, MDP bytes, episodes, steps per episode, time per step, training time and
    the exact optimum's time: against cells (``size``) and against targets (``targets``, both a
    power law and a factor per target). Episodes and times over the converged instances only (an
    instance that ran out of budget is a lower bound, which would bend the fit)."""
    out = {}
    for sweep, x_name in (("size", "cells"), ("targets", "targets")):
        mine = [r for r in records if r["sweep"] == sweep and r.get("states")]
        conv = [r for r in mine if r["converged"]]
        quantities = {"states": (mine, lambda r: r["states"]),
                      "mdp_bytes": ([r for r in mine if r.get("mdp_bytes")], lambda r: r["mdp_bytes"]),
                      "episodes": (conv, lambda r: r["episodes"]),
                      "steps_per_episode": (conv, lambda r: r["steps"] / r["episodes"]),
                      "ns_per_step": (conv, lambda r: 1e9 * (r["train_seconds"] - r["check_seconds"]) / r["steps"]),
                      "train_seconds": (conv, lambda r: r["train_seconds"]),
                      "exact_seconds": ([r for r in mine if r.get("exact_seconds")], lambda r: r["exact_seconds"])}
        fits = {}
        for q, (rows, value) in quantities.items():
            xs, ys = [r[x_name] for r in rows], [value(r) for r in rows]
            fits[q] = {"power_law": fit_power_law(xs, ys)}
            if sweep == "targets":
                fits[q]["exponential"] = fit_exponential(xs, ys)
        out[sweep] = {"x": x_name, "instances": len(mine), "converged": len(conv), "fits": fits}
    return out


def breaking_point(records: list[dict]) -> dict:
    """Where QL stops converging within its budget, along the size sweep and the targets sweep."""
    out = {}
    for sweep, x_name in (("size", "cells"), ("targets", "targets")):
        points = sorted({r[x_name] for r in records if r["sweep"] == sweep})
        by = {x: [r for r in records if r["sweep"] == sweep and r[x_name] == x] for x in points}
        all_ok = [x for x in points if by[x] and all(r["converged"] for r in by[x])]
        failed = [x for x in points if any(not r["converged"] for r in by[x])]
        largest_ok = max((x for x in all_ok if not failed or x < min(failed)), default=None)
        out[sweep] = {"x": x_name, "largest_all_converged": largest_ok, "first_not_converged": min(failed, default=None),
                      "converged_share": {str(x): float(np.mean([r["converged"] for r in by[x]])) for x in points}}
    return out


def _pm(fit: dict, key: str = "exponent", digits: int = 2) -> str:
    v = fit[key]
    if not math.isfinite(v["value"]):
        return "-"
    return f"{v['value']:.{digits}f} [{v['low']:.{digits}f}, {v['high']:.{digits}f}]"


def answer(summary: dict) -> str:
    """The study's answer in plain words, from its records and fits."""
    recs, fits, bp = summary["records"], summary["fits"], summary["breaking_point"]
    meta = summary["meta"]
    lines = []
    size = fits["size"]["fits"]
    b = bp["size"]
    ok_cells = b["largest_all_converged"]
    if ok_cells is not None:
        at = [r for r in recs if r["sweep"] == "size" and r["cells"] == ok_cells]
        side = at[0]["rows"]
        lines.append(
            f"- Map size (4 targets, warehouse layouts, {meta['seeds']} seed{'s' if meta['seeds'] > 1 else ''} each): QL converged within its budget of "
            f"{meta['max_episodes']:,} episodes on every map up to {side} x {side} cells ({_mean(r['states'] for r in at):,.0f} "
            f"states), there after {_mean(r['episodes'] for r in at):,.0f} episodes and {_mean(r['train_seconds'] for r in at):.1f} s "
            f"on average, its paths then costing {_mean(r.get('gap_pct_at_convergence') for r in at):.2f} % more than the exact "
            f"optimum; trained on to {SETTLE_FACTOR}x those episodes (or the budget) it succeeds from "
            f"{100 * _mean(r['success_rate'] for r in at):.1f} % of the starts, {_mean(r['gap_pct'] for r in at):.2f} % above the "
            f"optimum (optimal on {100 * _mean(r['share_optimal_all'] for r in at):.1f} % of all starts"
            + (f"; the exact discounted optimum's greedy policy is {_mean(r.get('vi_gap_pct') for r in at):.2f} % above, the "
               "part the discount explains" if math.isfinite(_mean(r.get('vi_gap_pct') for r in at)) else "")
            + "), while the exact optimum of every start takes "
            f"{_mean(r['exact_seconds'] for r in at):.2f} s, {_mean(r['train_seconds'] for r in at) / max(_mean(r['exact_seconds'] for r in at), 1e-9):.0f} "
            f"times less than training.")
    if b["first_not_converged"] is not None:
        at = [r for r in recs if r["sweep"] == "size" and r["cells"] == b["first_not_converged"]]
        side = at[0]["rows"]
        lines.append(f"- It first failed to converge at {side} x {side} cells: {sum(not r['converged'] for r in at)} of {len(at)} "
                     f"seeds ran out of budget"
                     + (f", succeeding from {100 * _mean(r['success_rate'] for r in at):.1f} % of the starts." if any(
                         r.get('success_rate') is not None for r in at) else " (the MDP was over the memory budget)."))
    else:
        lines.append("- It converged at every size of the sweep.")
    terms = {k: size[k]["power_law"] for k in ("episodes", "steps_per_episode", "ns_per_step")}
    finite = {k: v for k, v in terms.items() if math.isfinite(v["exponent"]["value"])}
    if finite:
        fastest = max(finite, key=lambda k: finite[k]["exponent"]["value"])
        lines.append(
            f"- Growth with the number of cells n (log-log fits, 95 % intervals): states ~ n^{_pm(size['states']['power_law'])}, "
            f"episodes needed ~ n^{_pm(size['episodes']['power_law'])}, steps per episode ~ n^{_pm(size['steps_per_episode']['power_law'])}, "
            f"time per step ~ n^{_pm(size['ns_per_step']['power_law'])}, so training time ~ n^{_pm(size['train_seconds']['power_law'])}; "
            f"the exact optimum ~ n^{_pm(size['exact_seconds']['power_law'])}. The fastest-growing term of training time is "
            f"{fastest.replace('_', ' ')}.")
    tg = fits["targets"]["fits"]
    if math.isfinite(tg["states"]["exponential"]["per_unit"]["value"]):
        lines.append(
            f"- Targets ({meta['target_map']} x {meta['target_map']} map): each target multiplies the states by "
            f"{_pm(tg['states']['exponential'], 'per_unit')}, the episodes needed by {_pm(tg['episodes']['exponential'], 'per_unit')} "
            f"and training time by {_pm(tg['train_seconds']['exponential'], 'per_unit')} (log-log exponents: "
            f"{_pm(tg['states']['power_law'])}, {_pm(tg['episodes']['power_law'])}, {_pm(tg['train_seconds']['power_law'])}; the "
            f"per-target factor fits with R² {tg['train_seconds']['exponential']['r2']:.3f} against {tg['train_seconds']['power_law']['r2']:.3f}).")
        tb = bp["targets"]
        lines.append(f"- QL converged on every seed up to {tb['largest_all_converged']} targets"
                     + (f" and first failed at {tb['first_not_converged']}." if tb["first_not_converged"] else
                        " of the sweep."))
    many = [r for r in recs if r["sweep"] == "many"]
    if many:
        ks = sorted({r["targets"] for r in many})
        parts = []
        for k in ks:
            at = [r for r in many if r["targets"] == k]
            g = _mean(r["greedy_gap_pct"].get("dijkstra") for r in at)
            t = _mean(r["tour_plan_ms"] for r in at)
            rg = _mean(r["routing_gap_pct"] for r in at)
            rt = _mean(r["routing_plan_ms"] for r in at)
            exact = math.isfinite(t)
            parts.append(f"{k}: greedy +{g:.1f} %{'' if exact else ' above the routing solver'}"
                         + (f", exact tour {t:.0f} ms" if exact else "")
                         + (f", routing +{rg:.2f} % in {rt:.0f} ms" if math.isfinite(rg) else
                            f", routing {rt:.0f} ms" if math.isfinite(rt) else ""))
        lines.append("- Many targets, QL left out (mean over seeds of the greedy Dijkstra's and the routing solver's cost "
                     "above the exact tour programme, and planning times per start): " + "; ".join(parts) + ".")
    lines.append(f"- In short: {practical(summary)}")
    return "\n".join(lines)


def practical(summary: dict) -> str:
    """One sentence: up to where tabular QL is the practical choice and what it costs there."""
    bp = summary["breaking_point"]["size"]
    recs = summary["records"]
    if bp["largest_all_converged"] is None:
        return "tabular QL did not converge on any map of the sweep."
    at = [r for r in recs if r["sweep"] == "size" and r["cells"] == bp["largest_all_converged"]]
    side = at[0]["rows"]
    tb = summary["breaking_point"]["targets"]["largest_all_converged"]
    return (f"on these layouts tabular QL is usable up to about {side} x {side} cells with 4 targets, and up to {tb} targets on a "
            f"{summary['meta']['target_map']} x {summary['meta']['target_map']} map; there it trains in "
            f"{_mean(r['train_seconds'] for r in at):.0f} s and its paths cost {_mean(r['gap_pct'] for r in at):.2f} % more than the "
            f"optimum, which one backward pass gives for every start in {_mean(r['exact_seconds'] for r in at):.2f} s. Past that, "
            "and wherever the exact pass fits in memory, the exact optimum is the better choice; past 16 targets, the routing "
            "solver over turn-aware legs.")


# ----------------------------------------------------------------------------------------------
# Figures


def _loglog(ax, rows, x, y, label, marker="o"):
    pts = [(r[x], y(r)) for r in rows if y(r) is not None and math.isfinite(y(r)) and y(r) > 0]
    if pts:
        ax.loglog(*zip(*pts), marker, ms=4, alpha=0.8, label=label)


def _fit_line(ax, rows, x, fit: dict | None, name: str) -> None:
    """The fitted power law ``factor * x**exponent`` over the x range of ``rows``, dashed."""
    law = (fit or {}).get("power_law")
    xs = [r[x] for r in rows if r.get(x)]
    if not law or not xs or not (math.isfinite(law["factor"]) and math.isfinite(law["exponent"]["value"])):
        return
    grid = np.geomspace(min(xs), max(xs), 50)
    ax.loglog(grid, law["factor"] * grid ** law["exponent"]["value"], "--", lw=1, color="0.4",
              label=f"{name} ~ {x}^{law['exponent']['value']:.2f}")


def plot_sweep(path: FilePath, records: list[dict], fits: dict, sweep: str) -> None:
    plt = pyplot()
    rows = [r for r in records if r["sweep"] == sweep]
    x = "cells" if sweep == "size" else "targets"
    conv = [r for r in rows if r["converged"]]
    failed = [r for r in rows if not r["converged"] and r.get("episodes")]
    fit = fits.get(sweep, {}).get("fits", {})  # fit_sweeps: power laws over the converged instances
    fig, axes = plt.subplots(2, 2, figsize=(10, 8), dpi=110)
    ax = axes[0][0]
    _loglog(ax, rows, x, lambda r: r["states"], "states")
    _loglog(ax, rows, x, lambda r: r.get("mdp_bytes"), "MDP bytes", "s")
    _fit_line(ax, rows, x, fit.get("states"), "states")
    ax.set_title("size of the MDP")
    ax = axes[0][1]
    _loglog(ax, conv, x, lambda r: r["episodes"], "episodes to converge")
    _loglog(ax, failed, x, lambda r: r["episodes"], "budget ran out", "rx")
    _loglog(ax, conv, x, lambda r: r["steps"] / r["episodes"], "steps per episode", "^")
    _fit_line(ax, conv, x, fit.get("episodes"), "episodes")
    ax.set_title("training effort")
    ax = axes[1][0]
    _loglog(ax, conv, x, lambda r: r["train_seconds"], "QL training (converged)")
    _loglog(ax, failed, x, lambda r: r["train_seconds"], "QL training (budget ran out)", "rx")
    _loglog(ax, rows, x, lambda r: r.get("exact_seconds"), "exact optimum, every start", "s")
    _loglog(ax, rows, x, lambda r: r.get("tour_prepare_seconds"), "tour programme (once per map)", "d")
    _fit_line(ax, conv, x, fit.get("train_seconds"), "training")
    ax.set_title("wall time (s)")
    ax = axes[1][1]
    pts = [(r[x], 100 * r["success_rate"]) for r in rows if r.get("success_rate") is not None]
    if pts:
        ax.semilogx(*zip(*pts), "o", ms=4, label="QL success from every start (%)")
    pts = [(r[x], r["gap_pct"]) for r in rows if r.get("gap_pct") is not None and math.isfinite(r["gap_pct"])]
    if pts:
        ax.semilogx(*zip(*pts), "s", ms=4, label="QL gap to the optimum (%)")
    pts = [(r[x], r["greedy_gap_pct"].get("dijkstra")) for r in rows if r["greedy_gap_pct"].get("dijkstra") is not None]
    if pts:
        ax.semilogx(*zip(*pts), "^", ms=4, label="greedy Dijkstra gap (%)")
    ax.set_title("quality")
    for ax in axes.flat:
        ax.set_xlabel("cells" if sweep == "size" else "targets")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle(f"Tabular QL on warehouse layouts: {'map size at 4 targets' if sweep == 'size' else 'number of targets'}")
    save_figure(fig, path)


def plot_many(path: FilePath, records: list[dict]) -> None:
    plt = pyplot()
    rows = [r for r in records if r["sweep"] in ("targets", "many")]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), dpi=110)
    for key, label in (("tour_plan_ms", "exact tour programme"), ("routing_plan_ms", "routing solver")):
        pts = [(r["targets"], r[key]) for r in rows if r.get(key) is not None]
        if pts:
            axes[0].semilogy(*zip(*pts), "o", ms=4, label=label)
    axes[0].set_title("planning time per start (ms)")
    for key, label in (("dijkstra", "greedy Dijkstra"), ("bfs", "greedy BFS")):
        pts = [(r["targets"], r["greedy_gap_pct"].get(key)) for r in rows if r["greedy_gap_pct"].get(key) is not None]
        if pts:
            axes[1].plot(*zip(*pts), "o", ms=4, label=label)
    pts = [(r["targets"], r["routing_gap_pct"]) for r in rows if r.get("routing_gap_pct") is not None]
    if pts:
        axes[1].plot(*zip(*pts), "s", ms=4, label="routing solver")
    axes[1].set_title("cost above the exact tour (%)")
    for ax in axes:
        ax.set_xlabel("targets")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------


def _csv_rows(records: list[dict]) -> list[dict]:
    return [{**r, **{f"{k}_gap_pct": r["greedy_gap_pct"].get(k) for k in ("dijkstra", "astar", "bfs")}} for r in records]


def format_records(records: list[dict]) -> str:
    """Markdown table of the records, one line per instance."""
    head = ["sweep", "map", "targets", "seed", "states", "episodes", "train (s)", "converged", "QL gap at conv. %",
            f"QL success % ({SETTLE_FACTOR}x)", f"QL gap % ({SETTLE_FACTOR}x)", "exact (s)", "greedy gap %", "tour (ms)",
            "routing gap %"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]

    def f(v, d=2):
        return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}f}"

    for r in records:
        lines.append(f"| {r['sweep']} | {r['rows']} x {r['cols']} | {r['targets']} | {r['seed']} | {r['states']:,} | "
                     f"{'-' if r['episodes'] is None else format(r['episodes'], ',')} | {f(r['train_seconds'])} | "
                     f"{'yes' if r['converged'] else 'no'} | {f(r.get('gap_pct_at_convergence'))} | "
                     f"{f(None if r['success_rate'] is None else 100 * r['success_rate'], 1)} | "
                     f"{f(r['gap_pct'])} | {f(r['exact_seconds'], 3)} | {f(r['greedy_gap_pct'].get('dijkstra'), 1)} | "
                     f"{f(r['tour_plan_ms'], 1)} | {f(r['routing_gap_pct'])} |")
    return "\n".join(lines)


def main(argv=None) -> dict:
    """The study; exits 130 on Ctrl-C, keeping the finished instances for --resume.

    The backend is joined (a Ray cluster at ``--address`` must answer) before the output folder is
    touched, so a bad address costs nothing that was on disk."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    with study_run(args, ["instances.jsonl"]) as files:
        return run_study(args, files, t_start)


def run_study(args, files: RunFiles, t_start: float) -> dict:
    from qlmujoco.tour import routing_available

    from .grid_sim import TqdmProgress

    out: FilePath = args.out
    load_start = load_average()
    tasks = instance_tasks(args)
    code = _code_hash()
    keys = [task_key(t, code) for t in tasks]
    if not routing_available():
        say('note: OR-Tools is not installed (pip install -e ".[routing]"): the routing solver is left out, and the '
            "greedy baselines past 16 targets have no reference")
    from qlmujoco.cli import phase, warm_up_kernels

    warm_up_kernels()
    with phase("loading the scaling study's own kernels (workers load them from the same cache)"):
        _warm_up()
    say(f"{len(tasks)} instances (largest first) on {args.backend} with {args.jobs or os.cpu_count()} workers")
    records = compute(keys, tasks, measure_instance, out / "instances.jsonl", resume=args.resume,
                      required=RECORD_FIELDS, backend=args.backend, jobs=args.jobs, address=args.address,
                      progress=TqdmProgress("scaling study", "instances"), what="instances")
    keep_only(out / "instances.jsonl", keys)  # this run's instances, none of an earlier run's
    files.add(out / "instances.jsonl")
    order = {"size": 0, "targets": 1, "many": 2}
    records = sorted(records, key=lambda r: (order[r["sweep"]], r["cells"], r["targets"], r["seed"]))
    write_csv(out / "instances.csv", _csv_rows(records), CSV_FIELDS)
    files.add(out / "instances.csv")
    meta = {"sizes": list(args.sizes), "size_targets": SIZE_TARGETS, "targets": list(args.targets), "many": list(args.many),
            "target_map": args.target_map, "seeds": args.seeds, "first_seed": args.first_seed,
            "max_episodes": args.max_episodes, "check_every": CHECK_EVERY, "check_growth": CHECK_GROWTH,
            "epsilon_decay_episodes": EPSILON_DECAY_EPISODES, "memory_budget_gb": args.memory_budget_gb,
            "greedy_starts": args.greedy_starts, "tour_starts": args.tour_starts,
            "routing_solutions": args.routing_solutions, "layout": asdict(WarehouseParams()),
            "quick": args.quick, "backend": args.backend, "jobs": args.jobs or os.cpu_count(), "resumed": args.resume,
            "qlmujoco": __version__, "cpu_count": os.cpu_count(), "load_average_start": load_start,
            "gaps": "QL: over the starts where it succeeded (share_optimal_all counts every start, a failure as not "
                    "optimal); greedy and tour planners: on seeded samples of starts",
            "timing": "wall time in a worker process; workers share the machine's cores (see jobs and the load)"}
    summary = {"meta": meta, "records": records, "fits": fit_sweeps(records), "breaking_point": breaking_point(records)}
    summary["answer"] = answer(summary)
    failed = draw_figures(out, files, (("scaling_size.png", lambda p: plot_sweep(p, records, summary["fits"], "size")),
                                       ("scaling_targets.png", lambda p: plot_sweep(p, records, summary["fits"], "targets")),
                                       ("many_targets.png", lambda p: plot_many(p, records))), say)
    meta["run_time_s"] = time.perf_counter() - t_start
    meta["load_average_end"] = load_average()
    files.add(write_json(out / "summary.json", summary))
    files.finish()
    print("\n" + format_records(records))
    print("\n" + summary["answer"])
    print(f"\n{len(records)} instances; total time {meta['run_time_s']:.0f} s (load average {load_start} at the start, "
          f"{meta['load_average_end']} at the end). Results in {out}/")
    if failed:
        raise SystemExit(f"error: {' and '.join(failed)} failed (above); every other output is in {out}/")
    return summary


if __name__ == "__main__":
    main()
