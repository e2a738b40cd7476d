"""Evaluate planners over a set of start poses: metrics and planning time per start, summaries.

Planning time is the median wall time of ``repeats`` calls of the prepared planner (`planners_for`)
for one start pose, measured with `time.perf_counter_ns`. It covers the planner call that returns a
`Path`; loading tables, building the MDP and compiling kernels happen before and are excluded.
"""

from __future__ import annotations

import time
from typing import Callable, Iterable

import numpy as np

from .grid import GridMap
from .mdp import RewardWeights
from .metrics import path_metrics
from .path import Path, Pose
from .planners import Planner

PER_START_FIELDS = (
    "planner", "seed", "row", "col", "heading", "success", "failure", "forward_moves", "length_m",
    "turns", "turns_after_first_move", "turn_actions", "cost", "planning_time_ms",
)


def all_start_poses(grid_map: GridMap) -> list[Pose]:
    """Every free cell with each of the four headings, row-major then heading order."""
    return [Pose(r, c, h) for r, c in grid_map.free_cells for h in range(4)]


def time_plan(plan: Planner, start: Pose, repeats: int = 5) -> tuple[Path, float]:
    """(path, median planning time in ms over ``repeats`` calls, ``repeats`` >= 1)."""
    if isinstance(repeats, bool) or not isinstance(repeats, int) or repeats < 1:
        raise ValueError(f"repeats must be an integer of at least 1, got {repeats!r}")
    times = []
    path = None
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        path = plan(start)
        times.append(time.perf_counter_ns() - t0)
    return path, float(np.median(times)) * 1e-6


def evaluate_planner(
    name: str,
    plan: Planner,
    starts: Iterable[Pose],
    grid_map: GridMap,
    weights: RewardWeights,
    repeats: int = 5,
    seed: int | None = None,
    progress: Callable[[], None] | None = None,
) -> tuple[list[dict], list[Path]]:
    """Plan from every start; returns (one row per start with `PER_START_FIELDS`, the paths).
    ``progress`` is called after each start (a progress bar's update)."""
    starts = list(starts)
    if not starts:
        raise ValueError(f"evaluate_planner({name!r}): no start poses")
    plan(starts[0])  # warm-up: compiled kernels and caches
    rows, paths = [], []
    for start in starts:
        path, ms = time_plan(plan, start, repeats)
        m = path_metrics(path, grid_map.cell_size, weights, obstacles=grid_map.obstacles)
        rows.append(
            {
                "planner": name,
                "seed": "" if seed is None else seed,
                "row": start.row,
                "col": start.col,
                "heading": start.heading,
                "success": m.success,
                "failure": path.failure or "",
                "forward_moves": m.forward_moves,
                "length_m": m.length_m,
                "turns": m.turns,
                "turns_after_first_move": m.turns_after_first_move,
                "turn_actions": m.turn_actions,
                "cost": m.cost,
                "planning_time_ms": ms,
            }
        )
        paths.append(path)
        if progress is not None:
            progress()
    return rows, paths


SUMMARY_METRICS = ("length_m", "turns", "turns_after_first_move", "forward_moves", "cost", "planning_time_ms")
"""Per-start fields that `summarize` averages (metres, 90-degree turns, moves, cost units, ms)."""


def _mean_sd(values: list[float]) -> tuple[float, float]:
    """(mean, population standard deviation) of ``values``; (nan, nan) when there are none."""
    if not values:
        return float("nan"), float("nan")
    a = np.asarray(values, dtype=float)
    return float(a.mean()), float(a.std())


def summarize(rows: list[dict], planner: str) -> dict:
    """Summary of ``planner``'s rows in ``rows`` (`PER_START_FIELDS` records).

    Path metrics (length m, turns, moves, cost) are averaged over the successful paths only: a
    failed path is an incomplete tour, so its length and cost say nothing about the task. Planning
    time (ms) is averaged over every path, failed ones included.

    Returns:
        ``planner``; ``n_paths`` (rows of this planner); ``n_success`` (successful paths, the count
        each path-metric mean is taken over); ``success_rate`` (n_success / n_paths, 0..1, NaN when
        there are no rows); for each metric in `SUMMARY_METRICS` its mean and ``<metric>_sd``
        (population standard deviation), NaN when averaged over no path. Never raises on empty or
        all-failed input.
    """
    mine = [r for r in rows if r["planner"] == planner]
    ok = [r for r in mine if r["success"]]
    record: dict = {
        "planner": planner,
        "n_paths": len(mine),
        "n_success": len(ok),
        "success_rate": len(ok) / len(mine) if mine else float("nan"),
    }
    for key in SUMMARY_METRICS:
        source = mine if key == "planning_time_ms" else ok
        record[key], record[f"{key}_sd"] = _mean_sd([r[key] for r in source])
    return record


def optimality_gap(rows: list[dict], planner: str, reference: str = "optimal") -> dict:
    """How far ``planner``'s cost lies above ``reference``'s from the same start pose.

    Compares every successful path of ``planner`` whose start pose (row, col, heading) also has a
    successful ``reference`` path; the difference is ``planner cost - reference cost`` (cost units
    of `metrics.path_metrics`), so it is >= 0 against the exact optimum.

    Returns:
        ``n_compared`` (pairs compared); ``cost_gap`` (mean difference); ``cost_gap_pct`` (mean of
        100 * difference / reference cost over the pairs whose reference cost is > 0: a start whose
        tour is already complete costs 0 and has no relative gap); ``share_optimal`` (share of
        pairs with equal cost, 0..1); ``worst_cost_gap`` (largest difference). Every value but
        ``n_compared`` is NaN when nothing can be compared (no successful path); never raises.
    """
    best = {(r["row"], r["col"], r["heading"]): r["cost"] for r in rows if r["planner"] == reference and r["success"]}
    diffs, rel = [], []
    for r in rows:
        key = (r["row"], r["col"], r["heading"])
        if r["planner"] == planner and r["success"] and key in best:
            diffs.append(r["cost"] - best[key])
            if best[key] > 0:
                rel.append((r["cost"] - best[key]) / best[key])
    nan = float("nan")
    diffs_a = np.asarray(diffs, dtype=float)
    return {
        "n_compared": len(diffs),
        "cost_gap": float(diffs_a.mean()) if diffs else nan,
        "cost_gap_pct": 100.0 * float(np.mean(rel)) if rel else nan,
        "share_optimal": float(np.mean(np.isclose(diffs_a, 0.0))) if diffs else nan,
        "worst_cost_gap": float(diffs_a.max()) if diffs else nan,
    }
