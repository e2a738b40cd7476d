"""Chapter 4's energy study: do fewer turns mean less energy for the simulated Pioneer 3-DX?

``python -m experiments.energy_study`` drives the paths of every planner (QL, the greedy Dijkstra,
A* and BFS, the exact optimum of the reward, and ``energy``: the exact optimum of a cost calibrated
in joules) from a seeded sample of start poses on each map with each controller, and measures time,
effort, mechanical, motor and battery energy and tracking error (`qlmujoco.batch`). Then:

1. **Fits** per map and controller, over the runs of the five reward-driven planners:
   battery energy, time and effort ``= a * length + b * turns + c`` (least squares, 95 % t
   intervals, `qlmujoco.fits`); the share of battery energy spent turning, ``b * turns / energy``
   at the means; the correlation of battery energy with turns and with length; and on what share
   of starts QL needs less battery energy than each other planner.
   The battery fit is also made per kind of turn, ``a * length + b_p * in-place turns + b_c *
   corners + c`` (a turn before the first move or a reversal is made on the spot, a corner can be
   rounded), and its residuals are set beside the single-turn fit's.
2. **The ``energy`` planner**: the exact optimum (`planners.plan_optimal`) with forward cost
   ``a * cell size`` (J per cell) and turn cost ``b`` (J per 90-degree turn) of the battery fit
   of that map and controller: optimal under that fitted linear cost, not under the simulated
   energy (the grid MDP prices every turn action alike, so it cannot tell a corner from a turn
   in place).
3. **Robustness**: the ranking of the planners by mean battery energy with each uncertain model
   parameter (rolling resistance, tyre scrub, electronics draw, motor resistance, the firmware's
   angular acceleration limits, the controllers' in-place turn rate) at half and at twice its
   value, and with the tyre scrub charged only while turning in place (``arc_scrub`` 0), on a
   subsample of starts, with the first controller.
4. **Turn-penalty sweep**: for each turn penalty (``--turn-costs``), QL trained with it and the
   exact optimum of it, driven from a subsample of starts with the first controller; the turn
   penalty whose paths need the least battery energy.

Outputs in ``--out`` (default ``results/energy_study/``): ``runs.jsonl`` (the run store that
``--resume`` continues), ``runs.csv`` (one row per run), ``summary.json`` (``records``, ``fits``,
``comparisons``, ``robustness``, ``sweep``, ``meta``), ``sweep.csv``, ``robustness.csv`` and the
figures ``energy_vs_turns.png``, ``energy_vs_length.png``, ``energy_boxplot.png``, ``sweep.png``.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import (OneLineParser, add_run_options, check_maps, check_run_options, count, machine,
                     markdown_table, pyplot, save_figure, study_run)
from .grid_sim import SimulationProgress, mean_sd, sample_starts
from qlmujoco import RewardWeights, load_map
from qlmujoco.batch import CONTROLLERS, resolve_params
from qlmujoco.evaluate import all_start_poses
from qlmujoco.fits import fit_linear, pearson
from qlmujoco.report import write_csv, write_json
from qlmujoco.runs import PLANNERS, Planning, make_spec, run_specs
from qlmujoco.store import keep_only

DEFAULT_MAPS = ("lars_map1", "lars_map2", "cba_library")
MAP_PRESETS = {"lars_map1": "lars2023", "lars_map2": "lars2023", "cba_library": "cba2022"}
"""Schedule and reward preset of each map (the dissertation's); other maps get ``lars2023``."""
REWARD_PLANNERS = ("ql", "dijkstra", "astar", "bfs", "optimal")
DISPLAY = {"ql": "QL", "dijkstra": "Dijkstra", "astar": "A*", "bfs": "BFS", "optimal": "Optimal", "energy": "Energy",
           "priced": "Priced"}
DEFAULT_TURN_COSTS = tuple(float(t) for t in range(11)) + (4.55,)
DEFAULT_STARTS, DEFAULT_ROBUST_STARTS, DEFAULT_SWEEP_STARTS = 10, 5, 10
UNCERTAIN = {
    "rolling_resistance": ("friction", ("rolling_resistance",)),
    "tyre_scrub": ("friction", ("tyre_torsional",)),
    "electronics_draw": ("drive_train", ("electronics_power",)),
    "motor_resistance": ("drive_train", ("armature_resistance",)),
    "angular_limits": ("drive_loop", ("angular_accel", "angular_decel")),
    "turn_speed": ("controller", ("turn_rate",)),
}
"""The uncertain model parameters of the robustness table: (group, fields) of `batch.resolve_params`,
scaled together. The controllers' in-place turn rate (``turn_rate`` None: speed / lookahead, 1.2
rad/s) and the firmware's rotational acceleration limits set how long a turn takes, and with the
electronics' draw that is most of what it costs. The yaw-rate cap (300 deg/s) is not varied: at
half its value it is still above every rate the controllers ask for."""
FACTORS = (0.5, 2.0)
SCRUB_ON_ARCS_OFF = "tyre scrub in place only"
"""The variant with the tyre scrub charged only while the robot turns in place (`energy.Friction.arc_scrub` 0):
with the default (the Coulomb moment at any radius) it brackets a rolling tyre's scrub."""
METRICS = ("time_s", "path_length_m", "turns", "effort_rad", "mechanical_energy_j", "motor_energy_j",
           "battery_energy_j", "mean_power_w", "tracking_rms_m", "tracking_max_m")
SUMMARY_FIELDS = ("map", "planner", "controller", "runs", "success_rate") + METRICS
FITTED = {"battery_energy_j": "J", "time_s": "s", "effort_rad": "rad"}
RUN_FIELDS = ("key", "map", "planner", "controller", "variant", "turn_penalty", "forward_cost", "turn_cost", "row",
              "col", "heading", "seed", "planned_ok", "plan_failure", "forward_moves", "path_length_m", "turns",
              "turns_after_first_move", "turn_actions", "success", "failure", "crashed", "time_s", "distance_m",
              "effort_rad", "mechanical_energy_j", "motor_energy_j", "battery_energy_j", "mean_power_w",
              "tracking_rms_m", "tracking_max_m", "contacts")


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("energy_study"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=list(DEFAULT_MAPS), help="maps (default: %(default)s)")
    ap.add_argument("--planners", nargs="+", default=list(PLANNERS), choices=PLANNERS, metavar="PLANNER",
                    help=f"planners, from {' '.join(PLANNERS)} (default: all)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=sorted(CONTROLLERS),
                    help="path followers (default: %(default)s); robustness and sweep use the first")
    ap.add_argument("--starts", type=count("--starts", 1, allow_all=True), default=DEFAULT_STARTS,
                    help=f"start poses per map, a seeded sample, the same for every planner, or 'all' "
                    f"(default {DEFAULT_STARTS})")
    ap.add_argument("--robust-starts", type=count("--robust-starts", 0, allow_all=True), default=DEFAULT_ROBUST_STARTS,
                    help=f"starts of the robustness table, a subsample of --starts; 0 skips it "
                    f"(default {DEFAULT_ROBUST_STARTS})")
    ap.add_argument("--sweep-starts", type=count("--sweep-starts", 0, allow_all=True), default=DEFAULT_SWEEP_STARTS,
                    help=f"starts of the turn-penalty sweep, a subsample of --starts; 0 skips it "
                    f"(default {DEFAULT_SWEEP_STARTS})")
    ap.add_argument("--turn-costs", nargs="+", type=float, default=list(DEFAULT_TURN_COSTS), metavar="T",
                    help="turn penalties of the sweep, reward -T per turn (default 0 1 ... 10 4.55)")
    ap.add_argument("--seed", type=count("--seed", 0), default=0,
                    help="seed of the start sample and of the Q-tables (default 0)")
    add_run_options(ap, "keep the runs in OUT/runs.jsonl, run only the others")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "energy_study", help="output folder")
    args = ap.parse_args(argv)
    if any(not math.isfinite(t) or t < 0 for t in args.turn_costs):
        ap.error(f"--turn-costs must be finite and >= 0, got {args.turn_costs}")
    check_run_options(ap, args)
    check_maps(ap, args.maps)
    args.turn_costs = sorted(set(args.turn_costs))
    args.planners = [p for p in PLANNERS if p in args.planners]
    return args


# ----------------------------------------------------------------------------------------------
# Specs


class Study:
    """The maps, start samples and model parameters of one study, and the specs built from them."""

    def __init__(self, args):
        self.args = args
        self.maps = {m.name: m for m in (load_map(a) for a in args.maps)}
        self.planning = Planning(self.maps.values())
        self.starts, self.robust_starts, self.sweep_starts = {}, {}, {}
        for name, m in self.maps.items():
            everything = all_start_poses(m)
            self.starts[name] = sample_starts(everything, args.starts, args.seed, f"--starts on {name}:")
            self.robust_starts[name] = self._sub(name, args.robust_starts)
            self.sweep_starts[name] = self._sub(name, args.sweep_starts)
        self.nominal = resolve_params()

    def _sub(self, name, n):
        pool = self.starts[name]
        if n == 0:
            return []
        if n == "all" or n >= len(pool):
            return list(pool)
        return sample_starts(pool, n, self.args.seed + 1)

    def weights(self, name: str, turn_penalty: float | None = None) -> RewardWeights:
        w = RewardWeights.preset(MAP_PRESETS.get(name, "lars2023"))
        return w if turn_penalty is None else replace(w, turn=-float(turn_penalty))

    def spec(self, name, planner, controller, start, weights, params=None, variant="nominal"):
        return make_spec(self.maps[name], planner, controller, start, weights,
                         schedule=MAP_PRESETS.get(name, "lars2023"), seed=self.args.seed,
                         params=params or self.nominal, variant=variant)

    def main_specs(self, planners):
        return [self.spec(n, p, c, s, self.weights(n)) for n in self.maps for p in planners
                for c in self.args.controllers for s in self.starts[n]]

    def energy_specs(self, calibrated: dict, controllers, starts=None, params=None, variant="nominal"):
        out = []
        for n in self.maps:
            for c in controllers:
                w = calibrated.get((n, c))
                if w is not None:
                    out += [self.spec(n, "energy", c, s, w, params, variant) for s in (starts or self.starts)[n]]
        return out

    def variants(self) -> dict[str, dict]:
        out = {}
        for label, (group, names) in UNCERTAIN.items():
            for f in FACTORS:
                params = {g: dict(v) for g, v in self.nominal.items()}
                for name in names:
                    params[group][name] = _nominal_value(self.nominal, group, name) * f
                out[f"{label} x{f:g}"] = params
        params = {g: dict(v) for g, v in self.nominal.items()}
        params["friction"]["arc_scrub"] = 0.0
        out[SCRUB_ON_ARCS_OFF] = params
        return out

    def robust_specs(self, planners, calibrated):
        c = self.args.controllers[0]
        out = []
        for variant, params in self.variants().items():
            out += [self.spec(n, p, c, s, self.weights(n), params, variant) for n in self.maps
                    for p in planners if p != "energy" for s in self.robust_starts[n]]
            if "energy" in planners:
                out += self.energy_specs(calibrated, [c], self.robust_starts, params, variant)
        return out

    def sweep_specs(self):
        c = self.args.controllers[0]
        return [self.spec(n, p, c, s, self.weights(n, t)) for n in self.maps for t in self.args.turn_costs
                for p in ("ql", "optimal") for s in self.sweep_starts[n]]


def _nominal_value(nominal: dict, group: str, name: str) -> float:
    """A parameter's nominal value; the controllers' turn rate None is speed / lookahead."""
    value = nominal[group][name]
    if value is None and name == "turn_rate":
        return nominal["controller"]["speed"] / nominal["controller"]["lookahead"]
    return float(value)


# ----------------------------------------------------------------------------------------------
# Analysis


def _select(rows, **where):
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def summarize(rows: list[dict], map_name: str, planner: str, controller: str) -> dict:
    """One summary record: success rate over every run, means and ``<metric>_sd`` over the
    successful runs only; NaN when none succeeded."""
    mine = _select(rows, map=map_name, planner=planner, controller=controller)
    ok = [r for r in mine if r["success"]]
    rec = {"map": map_name, "planner": planner, "controller": controller, "runs": len(mine),
           "success_rate": len(ok) / len(mine) if mine else math.nan}
    for k in METRICS:
        rec[k], rec[f"{k}_sd"] = mean_sd(r[k] for r in ok)
    return rec


def fit_runs(rows: list[dict]) -> dict:
    """``quantity = a * length + b * turns + c`` for each of `FITTED` over the successful runs of
    the reward-driven planners, and battery energy by kind of turn (`fit_by_kind`)."""
    ok = [r for r in rows if r["success"] and r["planner"] in REWARD_PLANNERS]
    cols = {"a": [r["path_length_m"] for r in ok], "b": [r["turns"] for r in ok]}
    out = {q: {**fit_linear(cols, [r[q] for r in ok]), "unit": {"a": f"{u}/m", "b": f"{u}/turn", "c": u}}
           for q, u in FITTED.items()}
    out[BY_KIND] = fit_by_kind(ok)
    return out


BY_KIND = "battery_energy_j_by_kind"
"""The fit of battery energy per kind of turn (``b_p`` in place, ``b_c`` corners)."""


def fit_by_kind(ok: list[dict]) -> dict:
    """``battery energy = a * length + b_p * in-place turns + b_c * corners + c`` over the runs
    ``ok``, with the residual standard deviations of this fit and of the single-turn fit."""
    cols = {"a": [r["path_length_m"] for r in ok], "b_p": [r["in_place_turns"] for r in ok],
            "b_c": [r["corner_turns"] for r in ok]}
    y = [r["battery_energy_j"] for r in ok]
    fit = {**fit_linear(cols, y), "unit": {"a": "J/m", "b_p": "J/turn", "b_c": "J/turn", "c": "J"}}
    single = fit_linear({"a": cols["a"], "b": [r["turns"] for r in ok]}, y)
    fit["residual_sd_j"], fit["single_turn_residual_sd_j"] = _residual_sd(fit), _residual_sd(single)
    return fit


def kind_counts(row: dict) -> tuple[int, int, int]:
    """(quarter turns before the first move, corners, reversals) of a run's record: the turns
    before the first move are ``turns - turns_after_first_move``, a reversal is 2 of the record's
    in-place turns after the first move (`metrics.turn_kinds`, `turn_price.turn_counts`)."""
    start = int(row["turns"]) - int(row["turns_after_first_move"])
    return start, int(row["corner_turns"]), (int(row["in_place_turns"]) - start) // 2


def fit_three_kinds(ok: list[dict]) -> dict:
    """``battery = a * length + b_s * start turns + b_c * corners + b_r * reversals + c`` over the
    runs ``ok``; where no run reverses (a column of zeros: no price to measure) the reversal is
    priced as two quarter turns in place, ``b_r = 2 b_s``, from the fit without it (``reversal_measured``
    False)."""
    counts = [kind_counts(r) for r in ok]
    cols = {"a": [r["path_length_m"] for r in ok], "b_s": [k[0] for k in counts], "b_c": [k[1] for k in counts]}
    y = [r["battery_energy_j"] for r in ok]
    if any(k[2] for k in counts):
        fit = fit_linear({**cols, "b_r": [k[2] for k in counts]}, y)
        if "note" not in fit:
            return {**fit, "reversal_measured": True}
    fit = fit_linear(cols, y)
    b_s = fit["coef"]["b_s"]
    fit["coef"]["b_r"] = {k: 2 * v for k, v in b_s.items() if k != "se"} | {"se": 2 * b_s["se"]}
    return {**fit, "reversal_measured": False}


def turn_prices(main_rows: list[dict], study: "Study", fits: dict) -> list[dict]:
    """Item 5 of issue 24, per map and controller: the prices of a quarter turn in place, a corner
    and a reversal (`fit_three_kinds`), the exact optimum under them (`turn_price.plan_priced`)
    from every start, on how many starts its path differs from the ``energy`` planner's (which
    prices every turn alike), the simulated battery energy of the differing paths against the
    energy planner's on the same starts, and the planners' ranking with the priced planner in."""
    from qlmujoco import Pose, build_mdp
    from qlmujoco.batch import simulate_paths
    from qlmujoco.planners import plan_optimal
    from qlmujoco.turn_price import TurnPrices, path_price, plan_priced

    out = []
    for n, m in study.maps.items():
        for c in study.args.controllers:
            rows = _select(main_rows, map=n, controller=c)
            ok = [r for r in rows if r["success"] and r["planner"] in REWARD_PLANNERS]
            fit = fit_three_kinds(ok)
            coef = {k: fit["coef"][k]["value"] for k in ("a", "b_s", "b_c", "b_r")}
            entry = {"map": n, "controller": c, "runs": fit["n"], "reversal_measured": fit["reversal_measured"],
                     "prices_j": {k: coef[k] for k in ("b_s", "b_c", "b_r")}, "j_per_m": coef["a"],
                     "intervals": {k: [fit["coef"][k]["low"], fit["coef"][k]["high"]] for k in ("b_s", "b_c", "b_r")}}
            w, _ = calibrated_weights(fits[n][c]["battery_energy_j"], m.cell_size)
            if "note" in fit or w is None or not all(math.isfinite(v) for v in coef.values()) or coef["a"] <= 0:
                out.append({**entry, "not_determined": fit.get("note", "a price is not finite or J/m <= 0")})
                continue
            prices = TurnPrices(coef["a"] * m.cell_size, *(max(0.0, coef[k]) for k in ("b_s", "b_c", "b_r")))
            mdp, energy_mdp = build_mdp(m, study.weights(n)), build_mdp(m, w)
            differ, saving = [], []
            for s in study.starts[n]:
                pose = s if isinstance(s, Pose) else Pose(*s)
                priced, alike = plan_priced(mdp, pose, prices), plan_optimal(energy_mdp, pose)
                if priced.success and alike.success and list(priced.actions) != list(alike.actions):
                    differ.append((pose, priced))
                    saving.append(path_price(alike, prices) - path_price(priced, prices))
            sims = simulate_paths(m, [p for _, p in differ], c, jobs=study.args.jobs, params=study.nominal) if differ else []
            by_start = {(r["row"], r["col"], r["heading"]): r for r in rows if r["planner"] == "energy"}
            pairs = [(sim["battery_energy_j"], by_start[(p.row, p.col, p.heading)]["battery_energy_j"])
                     for (p, _), sim in zip(differ, sims)
                     if sim["success"] and by_start.get((p.row, p.col, p.heading), {}).get("success")]
            priced_rows = [{**by_start[(p.row, p.col, p.heading)], "planner": "priced", **sim}
                           for (p, _), sim in zip(differ, sims) if (p.row, p.col, p.heading) in by_start]
            same = [{**r, "planner": "priced"} for k, r in by_start.items()
                    if k not in {(p.row, p.col, p.heading) for p, _ in differ}]
            planners = [p for p in study.args.planners]
            before = ranking(rows, planners)["order"]
            after = ranking(rows + priced_rows + same, planners + ["priced"])["order"]
            out.append({**entry, "not_determined": None, "starts": len(study.starts[n]), "paths_differ": len(differ),
                        "predicted_saving_j": float(np.mean(saving)) if saving else 0.0,
                        "measured": {"starts": len(pairs), "priced_j": float(np.mean([a for a, _ in pairs])) if pairs
                                     else math.nan, "energy_j": float(np.mean([b for _, b in pairs])) if pairs
                                     else math.nan},
                        "order": before, "order_with_priced": after,
                        "ranking_changed": [g for g in after if "priced" not in g] != [[p for p in g] for g in before]})
    return out


def format_turn_prices(rows: list[dict]) -> str:
    return markdown_table(
        ["map", "controller", "in place (J / quarter)", "corner (J)", "reversal (J)", "paths that differ",
         "predicted saving (J)", "measured: priced / energy planner (J)", "ranking with the priced planner"],
        [[r["map"], r["controller"]] + ([f"not determined: {r['not_determined']}"] + [""] * 6 if r["not_determined"] else
          [f"{r['prices_j']['b_s']:.1f}", f"{r['prices_j']['b_c']:.1f}",
           f"{r['prices_j']['b_r']:.1f}" + ("" if r["reversal_measured"] else " (2 x in place: no reversal run)"),
           f"{r['paths_differ']} of {r['starts']}", f"{r['predicted_saving_j']:.1f}",
           f"{_num(r['measured']['priced_j'], 0)} / {_num(r['measured']['energy_j'], 0)} ({r['measured']['starts']} starts)",
           format_order(r["order_with_priced"]) + (" (changed)" if r["ranking_changed"] else "")])
         for r in rows])


def _residual_sd(fit: dict) -> float:
    """sqrt(RSS / (n - p)) of a `fit_linear` result (NaN without residual degrees of freedom)."""
    n, dof, rmse = fit.get("n", 0), fit.get("dof", 0), fit.get("rmse", math.nan)
    return rmse * math.sqrt(n / dof) if dof > 0 and math.isfinite(rmse) else math.nan


def calibrated_weights(fit: dict, cell_size: float) -> tuple[RewardWeights | None, dict]:
    """Reward weights whose exact optimum minimises the battery fit: forward cost ``a * cell_size``
    J per cell, turn cost ``b`` J per turn (each at least 1e-6 J: the exact solver needs positive
    costs). None when the fit failed."""
    a, b = fit["coef"]["a"]["value"], fit["coef"]["b"]["value"]
    if not (math.isfinite(a) and math.isfinite(b)):
        return None, {"note": fit.get("note", "fit failed")}
    forward = float(f"{max(a * cell_size, 1e-6):.6g}")
    turn = float(f"{max(b, 1e-6):.6g}")
    w = RewardWeights(step=-forward, turn=-(turn - forward), collision=-100.0, target=100.0)
    return w, {"forward_cost_j_per_cell": forward, "turn_cost_j_per_turn": turn, "turn_over_cell": turn / forward}


def wins(rows: list[dict], planner: str, other: str, field: str = "battery_energy_j") -> dict:
    """On the starts where both succeeded: the share where ``planner`` needs less of ``field``
    than ``other``, the share with exactly the same value (the same path), and how many starts."""
    a = {(r["row"], r["col"], r["heading"]): r[field] for r in rows if r["planner"] == planner and r["success"]}
    b = {(r["row"], r["col"], r["heading"]): r[field] for r in rows if r["planner"] == other and r["success"]}
    common = sorted(set(a) & set(b))
    if not common:
        return {"starts": 0, "less": math.nan, "equal": math.nan}
    return {"starts": len(common), "less": float(np.mean([a[k] < b[k] for k in common])),
            "equal": float(np.mean([a[k] == b[k] for k in common]))}


def compare(rows: list[dict], fit: dict, planners) -> dict:
    """The chapter 4 numbers of one map and controller (nominal runs)."""
    ok = [r for r in rows if r["success"] and r["planner"] in REWARD_PLANNERS]
    energy = np.array([r["battery_energy_j"] for r in ok])
    b = fit["battery_energy_j"]["coef"]["b"]["value"]
    turns = np.array([r["turns"] for r in ok], dtype=float)
    out = {
        "runs": len(ok),
        "turning_share": float(b * turns.mean() / energy.mean()) if len(ok) else math.nan,
        "corr_energy_turns": pearson(energy, turns),
        "corr_energy_length": pearson(energy, [r["path_length_m"] for r in ok]),
        "ql_less_energy_than": {o: wins(rows, "ql", o) for o in planners if o != "ql"} if "ql" in planners else {},
    }
    if "energy" in planners:
        out["energy_less_energy_than"] = {o: wins(rows, "energy", o) for o in planners if o != "energy"}
    return out


def ranking(rows: list[dict], planners, field: str = "battery_energy_j") -> dict:
    """Planners ordered by mean ``field`` over the starts where every one of them succeeded;
    planners whose means agree to 1e-9 relative (the same paths) share a rank."""
    by = {p: {(r["row"], r["col"], r["heading"]): r[field] for r in rows if r["planner"] == p and r["success"]}
          for p in planners}
    common = set.intersection(*(set(v) for v in by.values())) if by else set()
    if not common:
        return {"starts": 0, "order": [], "means": {}}
    means = {p: float(np.mean([by[p][k] for k in sorted(common)])) for p in planners}
    order: list[list[str]] = []
    for p in sorted(planners, key=lambda p: (means[p], p)):
        if order and math.isclose(means[p], means[order[-1][0]], rel_tol=1e-9):
            order[-1].append(p)
        else:
            order.append([p])
    return {"starts": len(common), "order": order, "means": means}


def format_order(order: list[list[str]]) -> str:
    return " < ".join(" = ".join(DISPLAY.get(p, p) for p in group) for group in order) or "-"


def robustness(main_rows: list[dict], robust_rows: list[dict], study: Study, planners) -> list[dict]:
    """One row per (map, variant): the battery-energy ranking with the first controller, on the
    robustness starts, and whether it differs from the nominal ranking on the same starts."""
    c = study.args.controllers[0]
    out = []
    for name in study.maps:
        keys = {(s.row, s.col, s.heading) for s in study.robust_starts[name]}
        if not keys:
            continue
        base = [r for r in _select(main_rows, map=name, controller=c) if (r["row"], r["col"], r["heading"]) in keys]
        nominal = ranking(base, planners)
        out.append({"map": name, "variant": "nominal", **nominal, "changed": False})
        for variant in study.variants():
            r = ranking(_select(robust_rows, map=name, variant=variant), planners)
            out.append({"map": name, "variant": variant, **r, "changed": r["order"] != nominal["order"]})
    return out


def sweep_table(rows: list[dict], study: Study) -> list[dict]:
    """Per map, planner and turn penalty: success rate, and means of length, turns, time and battery
    energy over the starts that succeeded at every turn penalty (``common_starts``)."""
    c = study.args.controllers[0]
    out = []
    for name in study.maps:
        keys = {(s.row, s.col, s.heading) for s in study.sweep_starts[name]}
        if not keys:
            continue
        for planner in ("ql", "optimal"):
            mine = _select(rows, map=name, planner=planner)
            by_tp = {t: {(r["row"], r["col"], r["heading"]): r for r in mine if r["turn_penalty"] == t}
                     for t in study.args.turn_costs}
            common = set(keys)
            for t in by_tp:
                common &= {k for k, r in by_tp[t].items() if r["success"]}
            block = []
            for t in study.args.turn_costs:
                runs = by_tp[t]
                rec = {"map": name, "planner": planner, "controller": c, "turn_penalty": t, "runs": len(runs),
                       "success_rate": float(np.mean([r["success"] for r in runs.values()])) if runs else math.nan,
                       "common_starts": len(common)}
                for k in ("path_length_m", "turns", "time_s", "battery_energy_j"):
                    rec[k] = mean_sd(runs[s][k] for s in sorted(common))[0]
                block.append(rec)
            energies = [r["battery_energy_j"] for r in block]
            best = int(np.nanargmin(energies)) if np.isfinite(energies).any() else -1
            for i, rec in enumerate(block):
                rec["least_energy"] = i == best
            out += block
    return out


# ----------------------------------------------------------------------------------------------
# Figures


def plot_fit(path, rows, fits, study, along: str) -> None:
    """Battery energy against turns (``along="turns"``) or length (``"path_length_m"``), each run
    with the other regressor's fitted part taken off, and the fitted line: one panel per map and
    controller."""
    plt = pyplot()
    maps, ctrls = list(study.maps), study.args.controllers
    fig, axes = plt.subplots(len(maps), len(ctrls), figsize=(4.6 * len(ctrls), 3.6 * len(maps)), dpi=110,
                             squeeze=False)
    other, coef, other_coef = ("path_length_m", "b", "a") if along == "turns" else ("turns", "a", "b")
    for i, name in enumerate(maps):
        for j, c in enumerate(ctrls):
            ax = axes[i][j]
            fit = fits.get(name, {}).get(c, {}).get("battery_energy_j")
            ok = [r for r in _select(rows, map=name, controller=c) if r["success"] and r["planner"] in REWARD_PLANNERS]
            if not fit or not ok or not math.isfinite(fit["coef"][coef]["value"]):
                ax.set_title(f"{name}, {c}: no fit")
                continue
            k, k_other, c0 = (fit["coef"][x]["value"] for x in (coef, other_coef, "c"))
            # Planners that agree from a start drive the same path: the same point. Each planner's
            # points are shifted sideways by a fixed amount so that none hides another.
            spread = 0.06 * (max(r[along] for r in ok) - min(r[along] for r in ok) or 1.0)
            for j, p in enumerate(REWARD_PLANNERS):
                mine = [r for r in ok if r["planner"] == p]
                if mine:
                    shift = spread * (j - (len(REWARD_PLANNERS) - 1) / 2) / (len(REWARD_PLANNERS) - 1)
                    ax.scatter([r[along] + shift for r in mine],
                               [r["battery_energy_j"] - k_other * r[other] for r in mine],
                               s=14, alpha=0.6, label=DISPLAY[p])
            xs = np.linspace(min(r[along] for r in ok), max(r[along] for r in ok), 50)
            ci = fit["coef"][coef]
            ax.plot(xs, k * xs + c0, "k-", lw=1.2,
                    label=f"fit: {k:.3g} {fit['unit'][coef]} (95 %: {ci['low']:.3g} to {ci['high']:.3g})")
            ax.set_title(f"{name}, {c}\n(each planner's points shifted by up to ±{spread / 2:.2g}: equal paths "
                         "stay visible)", fontsize=8)
            ax.set_xlabel("turns (90-degree units)" if along == "turns" else "path length (m)")
            ax.set_ylabel(f"battery energy less what its {'length' if along == 'turns' else 'turns'} cost (J)",
                          fontsize=8)
            ax.legend(fontsize=6)
            ax.grid(alpha=0.3)
    save_figure(fig, path)


def plot_boxes(path, rows, study, planners) -> None:
    """Box plots of battery energy per planner and controller, one panel per map."""
    plt = pyplot()
    maps, ctrls = list(study.maps), study.args.controllers
    fig, axes = plt.subplots(len(maps), 1, figsize=(max(6.0, 0.75 * len(planners) * (len(ctrls) + 1)), 3.4 * len(maps)),
                             dpi=110, squeeze=False)
    colours = ["tab:blue", "tab:orange", "tab:green"]
    for ax, name in zip(axes[:, 0], maps):
        for j, c in enumerate(ctrls):
            data = [[r["battery_energy_j"] for r in _select(rows, map=name, controller=c, planner=p) if r["success"]]
                    for p in planners]
            pos = np.arange(len(planners)) * (len(ctrls) + 1) + j
            keep = [k for k, d in enumerate(data) if d]
            if keep:
                b = ax.boxplot([data[k] for k in keep], positions=pos[keep], widths=0.8, patch_artist=True,
                               medianprops={"color": "black", "linewidth": 1.6})
                for patch in b["boxes"]:
                    patch.set_facecolor(colours[j % 3])
                    patch.set_alpha(0.5)
            ax.plot([], [], "s", color=colours[j % 3], alpha=0.5, label=c)
        ax.set_xticks(np.arange(len(planners)) * (len(ctrls) + 1) + (len(ctrls) - 1) / 2)
        ax.set_xticklabels([DISPLAY[p] for p in planners], fontsize=8)
        ax.set_ylabel("battery energy per run (J)")
        ax.set_title(f"{name} (black line: median)", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3, axis="y")
    save_figure(fig, path)


def plot_sweep(path, table, study) -> None:
    """Length, turns, time and battery energy against the turn penalty, one column per map; the
    turn penalty of least measured energy marked."""
    plt = pyplot()
    maps = [m for m in study.maps if any(r["map"] == m for r in table)]
    quantities = (("path_length_m", "path length (m)"), ("turns", "turns (90-degree units)"),
                  ("time_s", "time (s)"), ("battery_energy_j", "battery energy (J)"))
    fig, axes = plt.subplots(len(quantities), max(1, len(maps)), figsize=(4.4 * max(1, len(maps)), 10), dpi=110,
                             squeeze=False, sharex=True)
    for j, name in enumerate(maps):
        for planner, style in (("ql", "o-"), ("optimal", "s--")):
            block = [r for r in table if r["map"] == name and r["planner"] == planner]
            xs = [r["turn_penalty"] for r in block]
            for i, (k, label) in enumerate(quantities):
                ax = axes[i][j]
                ax.plot(xs, [r[k] for r in block], style, ms=4, label=DISPLAY[planner])
                best = [r for r in block if r["least_energy"]]
                if best:
                    ax.axvline(best[0]["turn_penalty"], color="tab:blue" if planner == "ql" else "tab:orange",
                               ls=":", lw=1)
                ax.set_ylabel(label)
                ax.grid(alpha=0.3)
        n = next((r["common_starts"] for r in table if r["map"] == name), 0)
        axes[0][j].set_title(f"{name} ({n} starts; dotted: least energy)", fontsize=9)
        axes[0][j].legend(fontsize=7)
        axes[-1][j].set_xlabel("turn penalty (reward units per 90-degree turn)")
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------
# Tables and the answer


def _num(x, digits=1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _pm(rec, k, digits=1) -> str:
    return f"{_num(rec.get(k), digits)} ± {_num(rec.get(f'{k}_sd'), digits)}"


def format_records(records: list[dict]) -> str:
    """Markdown table of the summary records (means ± sd over the successful runs)."""
    head = ("| map | planner | controller | runs | success % | time (s) | length (m) | turns | effort (rad) | "
            "mech. (J) | motor (J) | battery (J) | power (W) | track RMS (cm) | track max (cm) |")
    lines = [head, "|" + " --- |" * 15]
    for r in records:
        lines.append(
            f"| {r['map']} | {DISPLAY.get(r['planner'], r['planner'])} | {r['controller']} | {r['runs']} | "
            f"{_num(100 * r['success_rate'])} | {_pm(r, 'time_s')} | {_pm(r, 'path_length_m', 2)} | "
            f"{_pm(r, 'turns', 2)} | {_pm(r, 'effort_rad', 0)} | {_pm(r, 'mechanical_energy_j')} | "
            f"{_pm(r, 'motor_energy_j')} | {_pm(r, 'battery_energy_j', 0)} | {_pm(r, 'mean_power_w', 2)} | "
            f"{_num(100 * r['tracking_rms_m'], 2)} | {_num(100 * r['tracking_max_m'], 2)} |")
    return "\n".join(lines)


def _ci(fit, k, digits=3) -> str:
    c = fit["coef"][k]
    if not math.isfinite(c["value"]):
        return "-"
    return f"{c['value']:.{digits}g} [{c['low']:.{digits}g}, {c['high']:.{digits}g}]"


def format_fits(fits: dict) -> str:
    """Markdown table: a (per m), b (per turn), c with 95 % intervals, per map, controller and quantity."""
    lines = ["| map | controller | quantity | a (per m) | b (per turn) | c | b / a (m per turn) | R² | runs |",
             "|" + " --- |" * 9]
    for name, per_c in fits.items():
        for c, per_q in per_c.items():
            for q, f in per_q.items():
                if q == BY_KIND:
                    continue
                a, b = f["coef"]["a"]["value"], f["coef"]["b"]["value"]
                lines.append(f"| {name} | {c} | {q} | {_ci(f, 'a')} | {_ci(f, 'b')} | {_ci(f, 'c')} | "
                             f"{_num(b / a if a else math.nan, 3)} | {_num(f['r2'], 3)} | {f['n']} |")
    return "\n".join(lines)


def format_fits_by_kind(fits: dict) -> str:
    """Markdown table: battery energy per turn in place and per corner, and the residuals beside
    the single-turn fit's."""
    lines = ["| map | controller | a (J/m) | b_p, in place (J/turn) | b_c, corner (J/turn) | residual sd (J) | "
             "single-turn fit's (J) | runs |", "|" + " --- |" * 8]
    for name, per_c in fits.items():
        for c, per_q in per_c.items():
            f = per_q.get(BY_KIND)
            if not f:
                continue
            lines.append(f"| {name} | {c} | {_ci(f, 'a')} | {_ci(f, 'b_p')} | {_ci(f, 'b_c')} | "
                         f"{_num(f['residual_sd_j'], 1)} | {_num(f['single_turn_residual_sd_j'], 1)} | {f['n']} |")
    return "\n".join(lines)


def kinds_matter(f: dict) -> bool:
    """Whether a turn in place and a corner cost measurably differently: their 95 % intervals do
    not overlap and the per-kind fit's residuals are at least 10 % smaller."""
    bp, bc = f["coef"]["b_p"], f["coef"]["b_c"]
    apart = bp["low"] > bc["high"] or bc["low"] > bp["high"]
    return bool(apart and f["residual_sd_j"] <= 0.9 * f["single_turn_residual_sd_j"])


def format_comparisons(comparisons: dict) -> str:
    """Markdown table: turning share, correlations, and where QL needs less battery energy."""
    others = sorted({o for per_c in comparisons.values() for v in per_c.values() for o in v["ql_less_energy_than"]},
                    key=PLANNERS.index)
    lines = ["| map | controller | turning share % | r(E, turns) | r(E, length) | "
             + " | ".join(f"QL < {DISPLAY[o]} % (= %)" for o in others) + " |", "|" + " --- |" * (5 + len(others))]
    for name, per_c in comparisons.items():
        for c, v in per_c.items():
            cells = []
            for o in others:
                w = v["ql_less_energy_than"].get(o)
                cells.append("-" if not w or not w["starts"] else f"{_num(100 * w['less'], 0)} ({_num(100 * w['equal'], 0)})")
            lines.append(f"| {name} | {c} | {_num(100 * v['turning_share'])} | {_num(v['corr_energy_turns'], 3)} | "
                         f"{_num(v['corr_energy_length'], 3)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def format_robustness(rows: list[dict]) -> str:
    return markdown_table(
        ["map", "model parameters", "starts", "ranking by battery energy (least first)", "changed?"],
        [[r["map"], r["variant"], r["starts"], format_order(r["order"]), "**yes**" if r["changed"] else "no"]
         for r in rows])


def format_sweep(table: list[dict]) -> str:
    return markdown_table(
        ["map", "planner", "turn penalty", "success %", "length (m)", "turns", "time (s)", "battery (J)",
         "least energy"],
        [[r["map"], DISPLAY[r["planner"]], f"{r['turn_penalty']:g}", _num(100 * r["success_rate"]),
          _num(r["path_length_m"], 2), _num(r["turns"], 2), _num(r["time_s"]), _num(r["battery_energy_j"], 1),
          "**yes**" if r["least_energy"] else ""] for r in table])


def answer(summary: dict) -> str:
    """Chapter 4's question answered in numbers, one paragraph per map and controller."""
    lines = ["Chapter 4 in numbers: does a path with fewer turns need less energy? (battery energy: motors plus "
             "electronics; fits over the runs of QL, Dijkstra, A*, BFS and the optimum)"]
    for name, per_c in summary["fits"].items():
        for c, per_q in per_c.items():
            fe, ft = per_q["battery_energy_j"], per_q["time_s"]
            a, b = fe["coef"]["a"]["value"], fe["coef"]["b"]["value"]
            comp = summary["comparisons"][name][c]
            cell = summary["meta"]["cell_size_m"][name]
            lines.append(
                f"- {name}, {c}: a 90-degree turn costs {_ci(fe, 'b')} J and {_ci(ft, 'b')} s, a metre "
                f"{_ci(fe, 'a')} J and {_ci(ft, 'a')} s (95 % intervals): one turn = {_num(b / a, 2)} m of driving "
                f"= {_num(b / (a * cell), 2)} cells (the reward's {summary['meta']['reward_turn_over_cell'][name]:.2f}). "
                f"Turning takes {_num(100 * comp['turning_share'])} % of the battery energy; r(energy, turns) = "
                f"{_num(comp['corr_energy_turns'], 2)}, r(energy, length) = {_num(comp['corr_energy_length'], 2)}.")
            beats = ", ".join(f"{DISPLAY[o]} on {_num(100 * w['less'], 0)} % ({_num(100 * w['equal'], 0)} % equal)"
                              for o, w in comp["ql_less_energy_than"].items() if w["starts"])
            if beats:
                lines.append(f"  QL needs less battery energy than {beats} of the starts where both succeeded.")
            kind = per_q.get(BY_KIND)
            if kind and math.isfinite(kind["coef"]["b_p"]["value"]):
                lines.append(
                    f"  By kind: a turn in place costs {_ci(kind, 'b_p')} J, a corner {_ci(kind, 'b_c')} J; residual sd "
                    f"{_num(kind['residual_sd_j'], 1)} J against {_num(kind['single_turn_residual_sd_j'], 1)} J with one "
                    f"turn cost: the kind {'matters' if kinds_matter(kind) else 'does not matter'} by the test (the two "
                    "95 % intervals apart and the residuals at least 10 % smaller).")
            energy_vs = {o: w for o, w in comp.get("energy_less_energy_than", {}).items() if w["starts"]}
            if energy_vs:
                lines.append("  Energy (optimal under the fitted linear cost, one price per turn) needs less battery "
                             "energy than " + ", ".join(f"{DISPLAY[o]} on {_num(100 * w['less'], 0)} % "
                                                        f"({_num(100 * w['equal'], 0)} % equal)"
                                                        for o, w in energy_vs.items()) + " of the starts.")
            means = [r for r in summary["records"] if r["map"] == name and r["controller"] == c]
            lines.append("  Mean battery energy: " + ", ".join(
                f"{DISPLAY[r['planner']]} {_num(r['battery_energy_j'], 0)} J" for r in means) + ".")
    rob = summary["robustness"]
    if rob:
        changed = [r for r in rob if r["changed"]]
        lines.append(f"- Robustness: the battery-energy ranking changes in {len(changed)} of "
                     f"{len(rob) - len({r['map'] for r in rob})} varied-parameter runs (each parameter halved and "
                     f"doubled, and the tyre scrub in place only)"
                     + (": " + "; ".join(f"{r['map']} {r['variant']}: {format_order(r['order'])}" for r in changed)
                        if changed else "") + ".")
    for r in summary["sweep"]:
        if r["least_energy"]:
            lines.append(f"- Sweep, {r['map']} {DISPLAY[r['planner']]}: least battery energy at turn penalty "
                         f"{r['turn_penalty']:g} ({_num(r['battery_energy_j'], 0)} J over {r['common_starts']} starts).")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------


OUTPUTS = ("runs.csv", "summary.json", "sweep.csv", "robustness.csv", "energy_vs_turns.png", "energy_vs_length.png",
           "energy_boxplot.png", "sweep.png")


def _later_specs(study: Study, args) -> int:
    """The specs of the second phase (energy planner, robustness, sweep): the bound on its
    simulations that the progress bar counts with until they are planned (identical paths are
    driven once, so there are fewer)."""
    n = len(study.robust_specs(args.planners, {})) + len(study.sweep_specs())
    if "energy" in args.planners:
        n += len(args.controllers) * sum(len(s) for s in study.starts.values())
        n += len(study.variants()) * sum(len(s) for s in study.robust_starts.values())
    return n


def run_all(study: Study, args) -> tuple[list, list, list, dict, dict]:
    """Every simulation of the study: (main rows, robustness rows, sweep rows, fits, calibration)."""
    store = args.out / "runs.jsonl"
    common = {"backend": args.backend, "jobs": args.jobs, "address": args.address, "planning": study.planning}
    base = [p for p in args.planners if p in REWARD_PLANNERS]
    main_specs = study.main_specs(base)
    bar = SimulationProgress(_later_specs(study, args))
    first, second = bar.phase(), bar.phase()
    main_rows = run_specs(main_specs, store, resume=args.resume, progress=first, **common)
    fits = {n: {c: fit_runs(_select(main_rows, map=n, controller=c)) for c in args.controllers} for n in study.maps}
    calibrated, calibration = {}, {}
    if "energy" in args.planners:
        for n, per_c in fits.items():
            for c, f in per_c.items():
                w, info = calibrated_weights(f["battery_energy_j"], study.maps[n].cell_size)
                calibration.setdefault(n, {})[c] = info
                if w is not None:
                    calibrated[(n, c)] = w
    energy = study.energy_specs(calibrated, args.controllers)
    robust = study.robust_specs(args.planners, calibrated)
    sweep = study.sweep_specs()
    rows = run_specs(energy + robust + sweep, store, resume=args.resume, quiet=True, progress=second, reuse=main_rows,
                     **common)
    bar.close()
    e, r = len(energy), len(robust)
    study.simulations = bar.simulations
    return main_rows + rows[:e], rows[e:e + r], rows[e + r:], fits, calibration


def main(argv=None) -> dict:
    """The study; exits 130 on Ctrl-C, keeping the finished runs for --resume.

    The backend is joined (a Ray cluster at ``--address`` must answer) before the output folder is
    touched, so a bad address costs nothing that was on disk."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    study = Study(args)
    with study_run(args, ["runs.jsonl"]) as files:
        return analyse_and_write(study, args, files, t_start)


def analyse_and_write(study: Study, args, files, t_start: float) -> dict:
    """Run every simulation, then write the tables, figures and summary and print the answer."""
    out: FilePath = args.out
    main_rows, robust_rows, sweep_rows, fits, calibration = run_all(study, args)
    sim_s = time.perf_counter() - t_start

    records = [summarize(main_rows, n, p, c) for n in study.maps for p in args.planners for c in args.controllers]
    comparisons = {n: {c: compare(_select(main_rows, map=n, controller=c), fits[n][c], args.planners)
                       for c in args.controllers} for n in study.maps}
    rob = robustness(main_rows, robust_rows, study, args.planners)
    sweep = sweep_table(sweep_rows, study)
    every = {r["key"]: r for r in main_rows + robust_rows + sweep_rows}
    meta = {
        "maps": list(study.maps), "planners": args.planners, "controllers": args.controllers,
        "seed": args.seed, "starts": {n: len(s) for n, s in study.starts.items()},
        "starts_asked": args.starts, "robust_starts": {n: len(s) for n, s in study.robust_starts.items()},
        "sweep_starts": {n: len(s) for n, s in study.sweep_starts.items()}, "turn_costs": args.turn_costs,
        "robustness_controller": args.controllers[0], "sweep_controller": args.controllers[0],
        "reward": {n: study.weights(n).to_dict() for n in study.maps},
        "reward_turn_over_cell": {n: study.weights(n).turn_cost / study.weights(n).forward_cost for n in study.maps},
        "cell_size_m": {n: m.cell_size for n, m in study.maps.items()},
        "model_parameters": study.nominal, "uncertain": {k: list(v) for k, v in UNCERTAIN.items()},
        "factors": list(FACTORS), "energy_planner_calibration": calibration,
        "runs": len(every), "simulations_driven": study.simulations, "backend": args.backend, "jobs": args.jobs, "resumed": args.resume,
        "means": "means and sds over the successful runs (success_rate x runs of them); success rate over all runs; "
        "a run whose plan failed counts as a failed run",
        "machine": machine(),
    }
    priced = turn_prices(main_rows, study, fits) if "energy" in args.planners else []
    summary = {"meta": meta, "records": records, "fits": fits, "comparisons": comparisons, "robustness": rob,
               "sweep": sweep, "turn_prices": priced}

    keep_only(out / "runs.jsonl", list(every))  # the store now holds this run's records and no others
    write_csv(out / "runs.csv", list(every.values()), RUN_FIELDS)
    write_csv(out / "sweep.csv", sweep)
    write_csv(out / "robustness.csv", [{**r, "order": format_order(r["order"])} for r in rob],
              ["map", "variant", "starts", "order", "changed"])
    plot_fit(out / "energy_vs_turns.png", main_rows, fits, study, "turns")
    plot_fit(out / "energy_vs_length.png", main_rows, fits, study, "path_length_m")
    plot_boxes(out / "energy_boxplot.png", main_rows, study, args.planners)
    if sweep:
        plot_sweep(out / "sweep.png", sweep, study)
    meta["run_time_s"] = time.perf_counter() - t_start
    meta["simulation_time_s"] = sim_s
    write_json(out / "summary.json", summary)
    files.finish()

    print("\n" + format_records(records))
    print("\nFits (95 % intervals):\n" + format_fits(fits))
    print("\nBattery energy by kind of turn (95 % intervals):\n" + format_fits_by_kind(fits))
    print("\n" + format_comparisons(comparisons))
    if priced:
        print("\nTurns priced by kind, and the exact optimum under those prices:\n" + format_turn_prices(priced))
    if rob:
        print(f"\nRobustness ({args.controllers[0]}):\n" + format_robustness(rob))
    if sweep:
        print(f"\nTurn-penalty sweep ({args.controllers[0]}):\n" + format_sweep(sweep))
    print("\n" + answer(summary))
    print(f"\n{len(every)} runs; total time {meta['run_time_s']:.0f} s. Results in {out}/")
    return summary


if __name__ == "__main__":
    main()
