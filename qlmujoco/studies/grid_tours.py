"""The grid study's two extensions: maps from real robots, and maps past the tabular method.

* ``--map FILE.yaml|FILE.map --cell-size S --targets R,C ...`` reads a ROS map_server or MovingAI
  map through `qlmujoco.map_import` (``--robot-radius``, ``--tile-size``); the targets are cells of
  the converted grid.
* A map with more targets than the tabular MDP holds (more than `mdp.MAX_TABULAR_TARGETS`:
  `tabular_refusal`; a map over the memory budget with fewer is refused before any work, as
  that is a map too large, not too many targets) runs the planners that still apply, the many-target
  planner ``tour`` (`qlmujoco.tour`) and the greedy Dijkstra, A* and BFS baselines, and says which
  it left out (QL, the MDP optimum, value iteration) and why (`run_tour_study`). The greedy
  planners' gaps are measured against ``tour``: the optimum when its exact programme ran (up to
  `tour.MAX_EXACT_TARGETS` targets), the routing solver's tours beyond (a heuristic).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path as FilePath

from tqdm import tqdm

from qlmujoco.cli import RunFiles, phase, say, warm_up_kernels
from qlmujoco.evaluate import PER_START_FIELDS, all_start_poses, evaluate_planner, optimality_gap, summarize
from qlmujoco.map_import import DEFAULT_ROBOT_RADIUS, load_any_map, parse_cell
from qlmujoco.mdp import MAX_TABULAR_TARGETS, RewardWeights, check_mdp_size
from qlmujoco.path import Pose
from qlmujoco.planners import DISPLAY_NAMES, plan_greedy
from qlmujoco.report import format_table, plot_paths, write_csv, write_json
from qlmujoco.tour import RoutingUnavailable, prepare_tour

from .common import draw_figures

GREEDY = ("dijkstra", "astar", "bfs")
STUDY_ROUTING_SOLUTIONS = 20
"""The routing solver's solutions per start in the study (it plans from every start pose; one
`tour.plan_tour` call on its own goes through `tour.ROUTING_SOLUTION_LIMIT`)."""


def _whole(text: str) -> int:
    if not text.strip().isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of at least 1, got {text!r}")
    return int(text)


def _cell(text: str):
    try:
        return parse_cell(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of metres, got {text!r}") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of metres, got {text!r}")
    return value


def _non_negative(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number of metres, got {text!r}") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a non-negative number of metres (0 allowed), got {text!r}")
    return value + 0.0  # -0.0 as 0.0


def add_import_options(ap: argparse.ArgumentParser) -> None:
    """The options of maps from real robots and of many-target maps."""
    g = ap.add_argument_group("maps from real robots (--map FILE.yaml or FILE.map) and many targets")
    g.add_argument("--cell-size", type=_positive, default=None, metavar="M",
                   help="cell size of the converted grid, m (needed for .yaml and .map)")
    g.add_argument("--targets", type=_cell, nargs="+", default=None, metavar="R,C",
                   help="targets as cells of the converted grid, in target order (needed for .yaml and .map)")
    g.add_argument("--robot-radius", type=_non_negative, default=None, metavar="M",
                   help=f"inflation radius, m (default {DEFAULT_ROBOT_RADIUS}: the Pioneer's turning sweep)")
    g.add_argument("--tile-size", type=_positive, default=None, metavar="M",
                   help="size of a MovingAI tile, m (default: the cell size, one tile per cell)")
    g.add_argument("--routing-solutions", type=_whole, default=STUDY_ROUTING_SOLUTIONS, metavar="N",
                   help="solutions the routing solver goes through per start pose past 16 targets (default "
                   f"{STUDY_ROUTING_SOLUTIONS}: the study plans from every start pose; more is slower and better)")


def load_study_map(args):
    """The study's map: a shipped name or file in the package's format, or an imported one."""
    return load_any_map(args.map, args.cell_size, args.targets, robot_radius=args.robot_radius,
                        tile_size=args.tile_size)


def tabular_refusal(grid_map) -> str | None:
    """Why the tabular MDP cannot hold ``grid_map``'s targets (`mdp.check_mdp_size` on a map with
    more than `mdp.MAX_TABULAR_TARGETS`), or None when they fit its visited set."""
    if grid_map.n_targets <= MAX_TABULAR_TARGETS:
        return None
    try:
        check_mdp_size(grid_map)
    except ValueError as exc:
        return str(exc)
    return None


def tour_planners(grid_map, weights: RewardWeights, solution_limit: int) -> tuple[dict, dict[str, str], str | None]:
    """(planners by name, left-out planners with why, tour method) for a map past the tabular MDP."""
    planners, left = {}, {}
    method = None
    try:
        tour = prepare_tour(grid_map, weights, solution_limit=solution_limit)
        planners["tour"], method = tour, tour.method
    except RoutingUnavailable as exc:
        left["tour"] = str(exc)
    for search in GREEDY:
        planners[search] = lambda start, search=search: plan_greedy(grid_map, start, search)
    return planners, left, method


def run_tour_study(args, grid_map, plot_start: Pose, files: RunFiles, why: str) -> tuple[dict, list[str]]:
    """The grid study without the tabular planners: ``tour`` and the greedy baselines from every start."""
    out: FilePath = args.out
    t_start = time.perf_counter()
    weights = RewardWeights.preset(args.reward)
    left = {"ql": why, "optimal": why, "vi_greedy": why}
    say(f"{grid_map.name}: left out QL, the MDP optimum and value iteration: {why}")
    warm_up_kernels()
    with phase(f"preparing the many-target planner for {grid_map.n_targets} targets"):
        planners, more, method = tour_planners(grid_map, weights, args.routing_solutions)
    left.update(more)
    for name, reason in more.items():
        say(f"left out {DISPLAY_NAMES.get(name, name)}: {reason}")
    starts = all_start_poses(grid_map)
    rows = []
    for name, plan in planners.items():
        repeats = 1 if (name == "tour" and method == "routing") else args.repeats
        with tqdm(total=len(starts), desc=f"{DISPLAY_NAMES.get(name, name)} from {len(starts)} start poses "
                  f"({repeats} call{'s' if repeats > 1 else ''} each)", unit="start", file=sys.stderr) as bar:
            rows += evaluate_planner(name, plan, starts, grid_map, weights, repeats, progress=lambda: bar.update(1))[0]
    files.add(write_csv(out / "per_start.csv", rows, PER_START_FIELDS))
    summary = []
    for name in planners:
        rec = summarize(rows, name)
        rec["path_length_m"], rec["path_length_m_sd"] = rec.pop("length_m"), rec.pop("length_m_sd")
        rec["path_length_cells_m"] = rec["path_length_m"] + grid_map.cell_size
        if name != "tour" and "tour" in planners:
            rec.update(optimality_gap(rows, name, reference="tour"))
        summary.append(rec)
    meta = {"map": grid_map.name, "map_hash": grid_map.content_hash, "cell_size": grid_map.cell_size,
            "targets": grid_map.n_targets, "reward_weights": weights.to_dict(), "forward_cost": weights.forward_cost,
            "turn_cost": weights.turn_cost, "start_poses": len(starts), "left_out": left, "tour_method": method,
            "gap_reference": ("tour: the exact optimum (dynamic programme over turn-aware legs)" if method == "exact" else
                              "tour: the routing solver's tours, a heuristic (no exact reference past 16 targets)"),
            "routing_solutions": args.routing_solutions if method == "routing" else None}
    files.add(write_json(out / "summary.json", {"meta": meta, "planners": summary}))
    if args.simulate:
        from .grid_sim import simulate_sample, summarize_sim

        sim_rows = simulate_sample(grid_map, None, None, starts, args, args.schedule, planners=list(planners),
                                   weights=weights)
        write_csv(out / "sim_per_start.csv", sim_rows, list(sim_rows[0]))
        for rec in summary:
            rec.update(summarize_sim(sim_rows, rec["planner"]))
        meta["simulation"] = {"controller": args.controller, "starts": len(sim_rows) // len(planners),
                              "starts_asked": args.starts, "sample_seed": args.sim_seed,
                              "means": "over the successful runs only (sim_runs_ok of sim_runs)"}
        write_json(out / "summary.json", {"meta": meta, "planners": summary})
    def draw_paths(path):
        plot_paths(path, grid_map, {n: p(plot_start) for n, p in planners.items()}, DISPLAY_NAMES,
                   title=f"{grid_map.name}: {grid_map.n_targets} targets from cell {plot_start.cell}, heading "
                         f"{plot_start.heading} (QL and the MDP optimum left out)")

    failed = draw_figures(out, files, (("paths.png", draw_paths),), say)
    print(f"\n{grid_map.name}: {grid_map.rows} x {grid_map.cols} grid, {len(grid_map.free_cells)} free cells, "
          f"{grid_map.n_targets} targets\n")
    print(format_table(summary, grid_map.name, DISPLAY_NAMES, tour_note(meta, summary)))
    if args.simulate:
        from .grid_sim import format_sim_table

        print("\nPhysical execution in MuJoCo:\n")
        print(format_sim_table(summary, DISPLAY_NAMES))
    print(f"\nTotal run time {time.perf_counter() - t_start:.0f} s. Results in {out}/ (listed in manifest.json)")
    return {"meta": meta, "planners": summary}, failed


def tour_note(meta: dict, summary: list[dict]) -> str:
    """The lines under the table: what was left out and why, and the greedy planners' gaps."""
    names = {**DISPLAY_NAMES, "vi_greedy": "value iteration"}
    lines = [f"Left out: {', '.join(names.get(k, k) for k in meta['left_out'])}: "
             + "; ".join(sorted(set(meta["left_out"].values())))]
    lines.append(f"Tour ({meta['tour_method'] or 'left out'}): gaps below are against {meta['gap_reference']}.")
    for r in summary:
        if "cost_gap_pct" in r:
            lines.append(f"{DISPLAY_NAMES.get(r['planner'], r['planner'])}: {r['cost_gap_pct']:.2f} % above Tour, equal on "
                         f"{100 * r['share_optimal']:.1f} % of paths.")
    return "\n".join(lines)
