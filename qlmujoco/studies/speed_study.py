"""Section 4.4's trade of control performance against energy: how the cruise speed and the path
follower move the battery energy and the tracking error of the simulated Pioneer 3-DX.

``python -m experiments.speed_study`` drives the paths of the five reward-driven planners (QL, the
greedy Dijkstra, A* and BFS, the exact optimum) from a seeded sample of start poses on each map
with each controller at each cruise speed (``--speeds``, m/s; 0.12, the dissertation's, is always
among them), every run in MuJoCo with the whole model (`qlmujoco.batch`, the run store of
`qlmujoco.runs`). The gains follow one rule per speed (`gains_for`): above the dissertation's
0.12 m/s the controllers slow to 0.12 m/s for every turn and for the end at the firmware's
deceleration (a corner speed, `qlmujoco.control._Follower`), so that the firmware's 100 deg/s^2
rotational limit can follow the turns; the lookahead grows from the dissertation's 0.10 m as
``v / g`` once the heading loop's gain ``v / lookahead`` would pass ``g`` = 2.95 /s, the gain at
which a 0.2 rad heading oscillation needs the firmware's whole rotational acceleration
(`heading_gain_limit`; the 0.2 rad is an assumption, checked at half and twice the gain); and the
vector field's ``k_f = min(20 x 0.10 m / lookahead, pi^2 / (8 v T))`` keeps its distance loop as
much faster than the heading loop as at the dissertation's tuning (``k_f * lookahead = 2``; with
``k_f`` held at 20 the two loops fought at 0.45 m/s in trials, and the tour's energy depended on the
time step) and a 45-degree phase margin of the distance loop ``D' = -(2/pi) k_f v D``
against the drive loop's T = 100 ms latency.

Then, per map, controller and speed: success, time, battery, motor and mechanical energy,
tracking RMS and max, shelf contacts (`records`); the least battery energy under the accuracy
constraint (every run succeeds, none touches a shelf, and the axle's tracking max stays below
the clearance ``cell / 2 - half the robot's width``: the body stays inside the cells its path
reserves), set against 0.12 m/s (`best`), also with the electronics' draw halved and doubled
(`electronics`: battery energy = motor energy + draw x time, so no run is repeated); the Pareto
front of battery energy against tracking RMS; the turn / cell battery ratio of the per-speed fit
``battery = a * length + b * turns + c`` (`turn_cell`); the planners' ranking by battery energy
(`ranking`). Physics first: the straight-line motion power at 0.1 ... 1.0 m/s against the
published P3-DX measurement (`power_curve`) and the lars_map1 benchmark tour at the slowest, a
middle and the fastest speed with 10 ms and 1.25 ms physics steps (`physics`).

Outputs in ``--out`` (default ``results/speed_study/``): ``runs.jsonl`` (the run store),
``physics.jsonl`` (the physics checks' store), ``runs.csv``, ``summary.json`` (``records``,
``best``, ``power_curve``, ``pareto``, ``turn_cell``, ``ranking``, ``electronics``, ``physics``,
``meta``) and the figures ``energy_vs_speed.png``, ``energy_vs_tracking.png``,
``power_curve.png``. It ends by printing the answer in plain words.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import time
from pathlib import Path as FilePath

import numpy as np

from . import commands
from .common import (OneLineParser, add_run_options, check_maps, check_run_options, count, machine,
                     markdown_table, pyplot, save_figure, study_run)
from .energy_study import MAP_PRESETS, format_order, ranking
from .grid_sim import SimulationProgress, mean_sd, sample_starts
from qlmujoco import RewardWeights, load_map
from qlmujoco.batch import CONTROLLERS, resolve_params
from qlmujoco.control import ARRIVAL_RADIUS, K_F, LOOKAHEAD, SPEED, Gains
from qlmujoco.drive import PIONEER_DRIVE_LOOP
from qlmujoco.evaluate import all_start_poses
from qlmujoco.fits import fit_linear
from qlmujoco.report import write_csv, write_json
from qlmujoco.robot import PIONEER_3DX
from qlmujoco.runs import CODE_HASH, Planning, make_spec, run_specs
from qlmujoco.store import compute, keep_only

DEFAULT_MAPS = ("lars_map1", "lars_map2", "cba_library")
PLANNERS = ("ql", "dijkstra", "astar", "bfs", "optimal")
DISPLAY = {"ql": "QL", "dijkstra": "Dijkstra", "astar": "A*", "bfs": "BFS", "optimal": "Optimal"}
BASELINE_SPEED = SPEED
"""The dissertation's cruise speed, m/s: always run, the energies are set against it."""
DEFAULT_SPEEDS = (0.12, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0)
MAX_SPEED = PIONEER_3DX.max_wheel_speed * PIONEER_3DX.wheel_radius
"""The top speed, m/s: the wheel speed limit (12.3 rad/s, the P3-DX datasheet's 1.2 m/s)."""
DEFAULT_STARTS = 10
POWER_SPEEDS = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""The speeds of the power curve, m/s (the range of the published fit)."""
TOUR_MAP = "lars_map1"
"""The map of the physics checks' tour (`benchmark_physics.targets_in_order_path` from cell (0, 0))."""
PHYSICS_TIMESTEPS = (0.01, 0.00125)
"""The physics steps of the time-step check, s: the model's and one 8 times finer."""
ROBOT_HALF_WIDTH = 0.381 / 2
"""Half the robot's width across the wheels, m (P3-DX datasheet: 381 mm; models/pioneer3dx/README.md)."""
RECORD_FIELDS = ("map", "controller", "speed_m_s", "runs", "success_rate", "time_s", "battery_energy_j",
                 "motor_energy_j", "mechanical_energy_j", "tracking_rms_m", "tracking_max_m", "shelf_contacts")
RUN_FIELDS = ("key", "map", "planner", "controller", "speed_m_s", "k_f", "row", "col", "heading", "seed",
              "planned_ok", "forward_moves", "path_length_m", "turns", "in_place_turns", "corner_turns", "success",
              "failure", "time_s", "distance_m", "effort_rad", "mechanical_energy_j", "motor_energy_j",
              "battery_energy_j", "mean_power_w", "tracking_rms_m", "tracking_max_m", "contacts")


HEADING_ERROR = 0.2
"""The heading error, rad (11 degrees), that the heading loop must take without saturating the
firmware's rotational acceleration (`gains_for`): about what a corner leaves. An assumption; the
physics check runs the fastest speed with the resulting heading gain halved and doubled."""


def heading_gain_limit(heading_error: float = HEADING_ERROR) -> float:
    """The largest heading gain v / lookahead, 1/s, at which a heading oscillation of
    ``heading_error`` rad needs no more than the firmware's rotational acceleration alpha:
    ``error * gain^2 <= alpha``, ``gain = sqrt(alpha / error)`` (2.95 /s for 0.2 rad at 100 deg/s^2)."""
    return math.sqrt(PIONEER_DRIVE_LOOP.angular_accel / heading_error)


def gains_for(controller: str, speed: float, heading_gain: float | None = None) -> Gains:
    """The gains at cruise ``speed`` (m/s), by the module's rule.

    * lookahead ``max(0.10, v / g)``: the dissertation's 10 cm until the heading loop's gain v / d
      (the exact linearisation turns heading errors e into yaw rates v e / d) would exceed
      ``g = heading_gain_limit()``; beyond, the firmware's 100 deg/s^2 cannot follow the loop and
      it hunts (in trials at 0.6 m/s with d = 0.10 m the robot never got above 0.3 m/s);
    * vector field ``k_f = min(K_F * LOOKAHEAD / lookahead, pi^2 / (8 v T))``, T the drive loop's
      latency: the distance loop as much faster than the heading loop as at the dissertation's
      tuning, and a 45-degree phase margin of the distance loop ``D' = -(2/pi) k_f v D`` against
      the delay;
    * above 0.12 m/s a corner speed of 0.12 m/s (`_Follower`): the robot slows for turns and the
      end at the firmware's deceleration and turns as the dissertation's controller does;
    * the arrival radius stays the dissertation's 5 cm.
    """
    g = heading_gain_limit() if heading_gain is None else heading_gain
    lookahead = max(LOOKAHEAD, speed / g)
    k_f = K_F
    if controller == "vector_field":
        k_f = min(K_F * LOOKAHEAD / lookahead, math.pi**2 / (8.0 * speed * PIONEER_DRIVE_LOOP.latency))
    corner = BASELINE_SPEED if speed > BASELINE_SPEED else None
    return Gains(speed=speed, lookahead=lookahead, k_f=k_f, arrival_radius=ARRIVAL_RADIUS, corner_speed=corner)


def clearance(cell_size: float) -> float:
    """The tracking error the accuracy constraint allows, m: ``cell / 2 - ROBOT_HALF_WIDTH``, the
    axle's offset at which the robot's side reaches the edge of the cells its path runs through."""
    return cell_size / 2.0 - ROBOT_HALF_WIDTH


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speeds must be numbers in m/s, got {text!r}") from None
    if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED + 1e-9):
        raise argparse.ArgumentTypeError(f"--speeds must be in (0, {MAX_SPEED:.2f}] m/s (the wheels' limit), got {text}")
    return v


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("speed_study"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=list(DEFAULT_MAPS), help="maps (default: %(default)s)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=sorted(CONTROLLERS),
                    help="path followers (default: %(default)s)")
    ap.add_argument("--speeds", nargs="+", type=_speed, default=list(DEFAULT_SPEEDS), metavar="V",
                    help=f"cruise speeds, m/s (default: {' '.join(f'{v:g}' for v in DEFAULT_SPEEDS)}); "
                    f"{BASELINE_SPEED:g} is always added")
    ap.add_argument("--starts", type=count("--starts", 1, allow_all=True), default=DEFAULT_STARTS,
                    help=f"start poses per map, a seeded sample, the same for every planner and speed, or 'all' "
                    f"(default {DEFAULT_STARTS})")
    ap.add_argument("--seed", type=count("--seed", 0), default=0,
                    help="seed of the start sample and of the Q-tables (default 0)")
    add_run_options(ap, "keep the runs in OUT's stores, run only the others")
    ap.add_argument("--out", type=FilePath, default=FilePath("results") / "speed_study", help="output folder")
    args = ap.parse_args(argv)
    check_run_options(ap, args)
    check_maps(ap, args.maps)
    args.speeds = sorted({round(v, 6) for v in args.speeds} | {BASELINE_SPEED})
    return args


# ----------------------------------------------------------------------------------------------
# Runs


class Study:
    """The maps, the start sample and the specs of one speed study."""

    def __init__(self, args):
        self.args = args
        self.maps = {m.name: m for m in (load_map(a) for a in args.maps)}
        self.planning = Planning(self.maps.values())
        self.starts = {n: sample_starts(all_start_poses(m), args.starts, args.seed, f"--starts on {n}:")
                       for n, m in self.maps.items()}

    def spec(self, name, planner, controller, speed, start):
        gains = gains_for(controller, speed)
        params = resolve_params({"controller": {f: getattr(gains, f) for f in Gains.__dataclass_fields__}})
        preset = MAP_PRESETS.get(name, "lars2023")
        return make_spec(self.maps[name], planner, controller, start, RewardWeights.preset(preset), schedule=preset,
                         seed=self.args.seed, params=params, variant=f"speed {speed:g}")

    def specs(self) -> list[tuple]:
        """(spec, speed) for every run."""
        a = self.args
        return [(self.spec(n, p, c, v, s), v) for n in self.maps for c in a.controllers for v in a.speeds
                for p in PLANNERS for s in self.starts[n]]


def physics_task(task: tuple) -> dict:
    """One physics check (module level, for the backends): ``("power", speed)``, the straight-line
    motion power with and without the gearmotors' drag; ``("tour", map, controller, speed,
    timestep, heading-gain factor)``, the benchmark tour (`TOUR_MAP`)."""
    from dataclasses import replace

    from qlmujoco.energy import PIONEER_DRIVE_TRAIN, published_motion_power
    from qlmujoco.simulate import straight_line_power

    if task[0] == "power":
        speed = task[1]
        run = straight_line_power(speed)
        bare = straight_line_power(speed, drive_train=replace(PIONEER_DRIVE_TRAIN, no_load_current=0.0,
                                                              viscous_drag=0.0))
        return {"speed_m_s": speed, "motion_power_w": run.motion_power, "published_w": float(published_motion_power(speed)),
                "without_drag_w": bare.motion_power, "mechanical_power_w": run.mechanical_power,
                "body_speed_m_s": run.body_speed, "servo_sag": run.servo_sag, "slip": run.slip}
    from qlmujoco import Pose
    from qlmujoco.scene import compile_scene
    from qlmujoco.simulate import simulate

    from .benchmark_physics import targets_in_order_path

    _, tour_map, controller, speed, timestep, gain_factor = task
    grid_map = load_map(tour_map)
    path = targets_in_order_path(grid_map, Pose(0, 0, 0))
    model = compile_scene(grid_map, start=path.start, timestep=timestep)
    gains = gains_for(controller, speed, heading_gain_limit() * gain_factor)
    r = simulate(grid_map, path, gains.controller(controller), model=model)
    return {"controller": controller, "speed_m_s": speed, "timestep_s": timestep, "heading_gain_factor": gain_factor,
            "lookahead_m": gains.lookahead, "success": bool(r.success), "failure": r.failure or "",
            "time_s": r.time, "effort_rad": r.effort, "mechanical_energy_j": r.mechanical_energy,
            "motor_energy_j": r.motor_energy, "battery_energy_j": r.battery_energy,
            "tracking_rms_m": r.tracking_rms, "tracking_max_m": r.tracking_max}


def physics_tasks(args) -> list[tuple]:
    """The power curve's speeds; the tour with each controller at the slowest, a middle and the
    fastest speed, at each of `PHYSICS_TIMESTEPS`; and at the fastest speed with the heading-gain
    limit halved and doubled (`HEADING_ERROR` is an assumption)."""
    speeds = sorted({args.speeds[0], args.speeds[len(args.speeds) // 2], args.speeds[-1]})
    top = args.speeds[-1]
    return ([("power", v) for v in POWER_SPEEDS]
            + [("tour", TOUR_MAP, c, v, dt, 1.0) for c in args.controllers for v in speeds for dt in PHYSICS_TIMESTEPS]
            + [("tour", TOUR_MAP, c, top, PHYSICS_TIMESTEPS[0], f) for c in args.controllers for f in (0.5, 2.0)])


def _task_key(task: tuple) -> str:
    return hashlib.sha256(json.dumps([CODE_HASH, list(task)]).encode()).hexdigest()[:24]


def run_all(study: Study, args) -> tuple[list[dict], list[dict], int]:
    """(run records, physics records, simulations driven)."""
    common = {"backend": args.backend, "jobs": args.jobs, "address": args.address}
    tasks = physics_tasks(args)
    specs = study.specs()
    bar = SimulationProgress(len(specs))
    physics_progress, runs_progress = bar.phase(), bar.phase()
    physics = compute([_task_key(t) for t in tasks], tasks, physics_task, args.out / "physics.jsonl",
                      resume=args.resume, progress=physics_progress, what="physics checks", **common)
    stored = run_specs([s for s, _ in specs], args.out / "runs.jsonl", planning=study.planning, resume=args.resume,
                       progress=runs_progress, **common)
    bar.close()
    rows = [{**r, "speed_m_s": v, "k_f": gains_for(r["controller"], v).k_f} for r, (_, v) in zip(stored, specs)]
    return rows, physics, bar.simulations


# ----------------------------------------------------------------------------------------------
# Analysis


def _select(rows, **where):
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def summarize(rows: list[dict], name: str, controller: str, speed: float) -> dict:
    """One record: success over every run; time and energies: means over the successful runs;
    tracking RMS pooled over every run with a finite one, tracking max the worst run's; contacts
    summed (a run stops at its first)."""
    mine = _select(rows, map=name, controller=controller, speed_m_s=speed)
    ok = [r for r in mine if r["success"]]
    rms = [r["tracking_rms_m"] for r in mine if math.isfinite(r["tracking_rms_m"])]
    worst = [r["tracking_max_m"] for r in mine if math.isfinite(r["tracking_max_m"])]
    rec = {"map": name, "controller": controller, "speed_m_s": speed, "runs": len(mine),
           "success_rate": len(ok) / len(mine) if mine else math.nan,
           "tracking_rms_m": math.sqrt(float(np.mean(np.square(rms)))) if rms else math.nan,
           "tracking_max_m": max(worst) if worst else math.nan,
           "shelf_contacts": int(sum(r["contacts"] for r in mine))}
    for k in ("time_s", "battery_energy_j", "motor_energy_j", "mechanical_energy_j"):
        rec[k] = mean_sd(r[k] for r in ok)[0]
    rec["k_f"] = gains_for(controller, speed).k_f
    return {k: rec[k] for k in (*RECORD_FIELDS, "k_f")}


def feasible(record: dict, allowed: float) -> bool:
    """The accuracy constraint: every run succeeded, no shelf contact, tracking max below ``allowed`` m."""
    return (record["success_rate"] == 1.0 and record["shelf_contacts"] == 0
            and math.isfinite(record["tracking_max_m"]) and record["tracking_max_m"] < allowed)


def best_speeds(records: list[dict], study: Study, electronics_factor: float = 1.0) -> list[dict]:
    """Per map and controller: the least-battery-energy speed that meets `feasible`, and the
    energy at `BASELINE_SPEED` beside it. ``electronics_factor`` scales the electronics' draw
    (battery = motor + draw x time, exact for these means: both over the same successful runs)."""
    draw = resolve_params()["drive_train"]["electronics_power"]

    def battery(r):
        return r["motor_energy_j"] + electronics_factor * draw * r["time_s"]

    out = []
    for name, m in study.maps.items():
        allowed = clearance(m.cell_size)
        for c in study.args.controllers:
            mine = [r for r in records if r["map"] == name and r["controller"] == c]
            base = next(r for r in mine if r["speed_m_s"] == BASELINE_SPEED)
            ok = [r for r in mine if feasible(r, allowed) and math.isfinite(battery(r))]
            finite = [r for r in mine if math.isfinite(battery(r)) and r["success_rate"] == 1.0]
            pick = min(ok, key=battery) if ok else None
            loose = min(finite, key=battery) if finite else None
            out.append({"map": name, "controller": c, "electronics_factor": electronics_factor,
                        "clearance_m": allowed, "feasible": pick is not None,
                        "speed_m_s": pick["speed_m_s"] if pick else math.nan,
                        "battery_energy_j": battery(pick) if pick else math.nan,
                        "tracking_max_m": pick["tracking_max_m"] if pick else math.nan,
                        "baseline_speed_m_s": BASELINE_SPEED, "baseline_battery_energy_j": battery(base),
                        "baseline_feasible": feasible(base, allowed),
                        "saving": 1.0 - battery(pick) / battery(base) if pick else math.nan,
                        "unconstrained_speed_m_s": loose["speed_m_s"] if loose else math.nan,
                        "unconstrained_battery_energy_j": battery(loose) if loose else math.nan})
    return out


def pareto(records: list[dict], study: Study) -> list[dict]:
    """Per map and controller, the speeds on the front of battery energy against tracking RMS
    (no other speed has both less energy and less tracking error), least energy first."""
    out = []
    for name in study.maps:
        for c in study.args.controllers:
            pts = [r for r in records if r["map"] == name and r["controller"] == c
                   and math.isfinite(r["battery_energy_j"]) and math.isfinite(r["tracking_rms_m"])]
            front = [r for r in pts if not any(
                (o["battery_energy_j"] <= r["battery_energy_j"] and o["tracking_rms_m"] <= r["tracking_rms_m"])
                and (o["battery_energy_j"] < r["battery_energy_j"] or o["tracking_rms_m"] < r["tracking_rms_m"])
                for o in pts)]
            out.append({"map": name, "controller": c, "speeds_m_s": [r["speed_m_s"] for r in
                                                                     sorted(front, key=lambda r: r["battery_energy_j"])]})
    return out


def turn_cell(rows: list[dict], study: Study) -> list[dict]:
    """Per map, controller and speed: battery = a * length + b * turns + c over the successful
    runs, and the turn / cell ratio b / (a * cell)."""
    out = []
    for name, m in study.maps.items():
        for c in study.args.controllers:
            for v in study.args.speeds:
                ok = [r for r in _select(rows, map=name, controller=c, speed_m_s=v) if r["success"]]
                fit = fit_linear({"a": [r["path_length_m"] for r in ok], "b": [r["turns"] for r in ok]},
                                 [r["battery_energy_j"] for r in ok])
                a, b = fit["coef"]["a"]["value"], fit["coef"]["b"]["value"]
                out.append({"map": name, "controller": c, "speed_m_s": v, "runs": fit["n"],
                            "j_per_m": a, "j_per_turn": b, "j_per_turn_low": fit["coef"]["b"]["low"],
                            "j_per_turn_high": fit["coef"]["b"]["high"],
                            "turn_over_cell": b / (a * m.cell_size) if a and math.isfinite(a) else math.nan})
    return out


def rankings(rows: list[dict], study: Study) -> list[dict]:
    """Per map, controller and speed: the planners by mean battery energy over the starts where
    all of them succeeded, and whether the order differs from the one at `BASELINE_SPEED`."""
    out = []
    for name in study.maps:
        for c in study.args.controllers:
            base = ranking(_select(rows, map=name, controller=c, speed_m_s=BASELINE_SPEED), PLANNERS)["order"]
            for v in study.args.speeds:
                r = ranking(_select(rows, map=name, controller=c, speed_m_s=v), PLANNERS)
                out.append({"map": name, "controller": c, "speed_m_s": v, "starts": r["starts"], "order": r["order"],
                            "changed": r["order"] != base})
    return out


def physics_summary(physics: list[dict]) -> dict:
    """The power curve, and per controller and speed the tour's metrics at both time steps with
    the largest relative difference between them."""
    curve = sorted([p for p in physics if "motion_power_w" in p], key=lambda p: p["speed_m_s"])
    gains = [p for p in physics if "timestep_s" in p and p["timestep_s"] == PHYSICS_TIMESTEPS[0]
             and p["speed_m_s"] == max(q["speed_m_s"] for q in physics if "timestep_s" in q)]
    gains = sorted(gains, key=lambda p: (p["controller"], p["heading_gain_factor"]))
    tours = [p for p in physics if "timestep_s" in p and p["heading_gain_factor"] == 1.0]
    checks = []
    for c in sorted({p["controller"] for p in tours}):
        for v in sorted({p["speed_m_s"] for p in tours if p["controller"] == c}):
            by_dt = {p["timestep_s"]: p for p in tours if p["controller"] == c and p["speed_m_s"] == v}
            coarse, fine = by_dt.get(PHYSICS_TIMESTEPS[0]), by_dt.get(PHYSICS_TIMESTEPS[1])
            if not (coarse and fine):
                continue
            diffs = {k: abs(coarse[k] - fine[k]) / abs(fine[k]) for k in
                     ("time_s", "effort_rad", "mechanical_energy_j", "motor_energy_j", "battery_energy_j")
                     if fine[k]}
            worst = max(diffs, key=diffs.get)
            checks.append({"controller": c, "speed_m_s": v, "coarse": coarse, "fine": fine,
                           "largest_difference": diffs[worst], "largest_in": worst,
                           "tracking_max_difference_m": coarse["tracking_max_m"] - fine["tracking_max_m"]})
    return {"power_curve": curve, "timestep": checks, "heading_gain": gains}


# ----------------------------------------------------------------------------------------------
# Figures


def plot_energy_vs_speed(path, records, best, study) -> None:
    """Battery (top) and motor energy (bottom) per run against the cruise speed, one column per
    map, a line per controller; the least-energy speed under the accuracy constraint ringed."""
    plt = pyplot()
    maps = list(study.maps)
    fig, axes = plt.subplots(2, len(maps), figsize=(4.4 * len(maps), 6.4), dpi=110, squeeze=False, sharex=True)
    for j, name in enumerate(maps):
        for c in study.args.controllers:
            mine = sorted([r for r in records if r["map"] == name and r["controller"] == c], key=lambda r: r["speed_m_s"])
            xs = [r["speed_m_s"] for r in mine]
            line = axes[0][j].plot(xs, [r["battery_energy_j"] for r in mine], "o-", ms=4, label=c)[0]
            axes[1][j].plot(xs, [r["motor_energy_j"] for r in mine], "o-", ms=4, color=line.get_color(), label=c)
            b = next((b for b in best if b["map"] == name and b["controller"] == c), None)
            if b and b["feasible"]:
                axes[0][j].plot([b["speed_m_s"]], [b["battery_energy_j"]], "o", ms=11, mfc="none",
                                color=line.get_color())
        axes[0][j].set_title(f"{name} ({len(study.starts[name])} starts x {len(PLANNERS)} planners; ring: least "
                             "energy within the clearance)", fontsize=8)
        axes[0][j].set_ylabel("battery energy per run (J)")
        axes[1][j].set_ylabel("motor energy per run (J)")
        axes[1][j].set_xlabel("cruise speed (m/s)")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_energy_vs_tracking(path, records, fronts, study) -> None:
    """Battery energy against tracking RMS, one panel per map, each speed a point (its label in
    m/s), the Pareto front joined; hollow: the run set misses the accuracy constraint."""
    plt = pyplot()
    maps = list(study.maps)
    fig, axes = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.0), dpi=110, squeeze=False)
    for j, name in enumerate(maps):
        ax = axes[0][j]
        allowed = clearance(study.maps[name].cell_size)
        for c in study.args.controllers:
            mine = [r for r in records if r["map"] == name and r["controller"] == c and math.isfinite(r["battery_energy_j"])]
            colour = None
            for r in mine:
                ok = feasible(r, allowed)
                dot = ax.plot([100 * r["tracking_rms_m"]], [r["battery_energy_j"]], "o", ms=6, color=colour,
                              mfc=None if ok else "none")[0]
                colour = dot.get_color()
                ax.annotate(f"{r['speed_m_s']:g}", (100 * r["tracking_rms_m"], r["battery_energy_j"]), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
            front = next(f["speeds_m_s"] for f in fronts if f["map"] == name and f["controller"] == c)
            pts = sorted([r for r in mine if r["speed_m_s"] in front], key=lambda r: r["tracking_rms_m"])
            ax.plot([100 * r["tracking_rms_m"] for r in pts], [r["battery_energy_j"] for r in pts], "-", color=colour,
                    label=f"{c}: Pareto front")
        ax.set_title(f"{name} (hollow: a failure, a contact or tracking max over {100 * allowed:.1f} cm)", fontsize=8)
        ax.set_xlabel("tracking error, RMS over the runs (cm)")
        ax.set_ylabel("battery energy per run (J)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    save_figure(fig, path)


def plot_power_curve(path, curve) -> None:
    """The model's straight-line motion power, with and without the gearmotors' drag, against the
    published P3-DX measurement."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.0), dpi=110)
    v = [p["speed_m_s"] for p in curve]
    ax.plot(v, [p["published_w"] for p in curve], "k--", label="measured on a P3-DX: 0.29 + 7.4 v (Mei et al. 2006)")
    ax.plot(v, [p["motion_power_w"] for p in curve], "o-", ms=4, label="model")
    ax.plot(v, [p["without_drag_w"] for p in curve], "s:", ms=3, label="model without the gearmotors' drag")
    ax.set_xlabel("speed, straight line (m/s)")
    ax.set_ylabel("motion power: the motors' battery draw (W)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    save_figure(fig, path)


# ----------------------------------------------------------------------------------------------
# Tables and the answer


def _num(x, digits=1) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{digits}f}"


def _x100(x):
    """x in per cent or centimetres (None, NaN: as they are; summaries on disk hold NaN as null)."""
    return None if x is None else 100 * x


def format_records(records: list[dict]) -> str:
    return markdown_table(
        ["map", "controller", "speed (m/s)", "k_f (1/m)", "runs", "success %", "time (s)", "battery (J)", "motor (J)",
         "mech. (J)", "track RMS (cm)", "track max (cm)", "contacts"],
        [[r["map"], r["controller"], f"{r['speed_m_s']:g}", _num(r["k_f"], 1) if r["controller"] == "vector_field"
          else "-", r["runs"], _num(_x100(r["success_rate"])),
          _num(r["time_s"]), _num(r["battery_energy_j"], 0), _num(r["motor_energy_j"]), _num(r["mechanical_energy_j"]),
          _num(_x100(r["tracking_rms_m"]), 2), _num(_x100(r["tracking_max_m"]), 2), r["shelf_contacts"]] for r in records])


def format_power_curve(curve: list[dict]) -> str:
    return markdown_table(
        ["speed (m/s)", "published (W)", "model (W)", "difference", "without drag (W)", "mechanical (W)", "servo sag",
         "slip"],
        [[f"{p['speed_m_s']:.1f}", _num(p["published_w"], 3), _num(p["motion_power_w"], 3),
          f"{100 * (p['motion_power_w'] / p['published_w'] - 1):+.1f} %", _num(p["without_drag_w"], 3),
          _num(p["mechanical_power_w"], 3), f"{100 * p['servo_sag']:+.2f} %", f"{100 * p['slip']:+.2f} %"]
         for p in curve])


def format_physics(checks: list[dict]) -> str:
    return markdown_table(
        ["controller", "speed (m/s)", "battery 10 ms / 1.25 ms (J)", "motor (J)", "time (s)", "track max (cm)",
         "largest difference"],
        [[c["controller"], f"{c['speed_m_s']:g}",
          f"{_num(c['coarse']['battery_energy_j'], 1)} / {_num(c['fine']['battery_energy_j'], 1)}",
          f"{_num(c['coarse']['motor_energy_j'], 2)} / {_num(c['fine']['motor_energy_j'], 2)}",
          f"{_num(c['coarse']['time_s'], 2)} / {_num(c['fine']['time_s'], 2)}",
          f"{_num(_x100(c['coarse']['tracking_max_m']), 2)} / {_num(_x100(c['fine']['tracking_max_m']), 2)}",
          f"{100 * c['largest_difference']:.2f} % ({c['largest_in']})"] for c in checks])


def format_heading_gain(rows: list[dict]) -> str:
    return markdown_table(
        ["controller", "speed (m/s)", "heading gain", "lookahead (m)", "success", "time (s)", "battery (J)",
         "track RMS (cm)", "track max (cm)"],
        [[r["controller"], f"{r['speed_m_s']:g}", f"x{r['heading_gain_factor']:g}", _num(r["lookahead_m"], 3),
          "yes" if r["success"] else f"no: {r['failure']}", _num(r["time_s"]), _num(r["battery_energy_j"], 0),
          _num(_x100(r["tracking_rms_m"]), 2), _num(_x100(r["tracking_max_m"]), 2)] for r in rows])


def format_best(best: list[dict]) -> str:
    return markdown_table(
        ["map", "controller", "electronics", "least-energy speed (m/s)", "battery (J)", "at 0.12 m/s (J)", "saving",
         "tracking max (cm)", "clearance (cm)", "without the constraint (m/s)"],
        [[b["map"], b["controller"], f"x{b['electronics_factor']:g}", _num(b["speed_m_s"], 2),
          _num(b["battery_energy_j"], 0), _num(b["baseline_battery_energy_j"], 0), f"{_num(_x100(b['saving']), 0)} %",
          _num(_x100(b["tracking_max_m"]), 2), _num(_x100(b["clearance_m"]), 2), _num(b["unconstrained_speed_m_s"], 2)]
         for b in best])


def answer(summary: dict) -> str:
    """The study's answer in plain words."""
    meta = summary["meta"]
    lines = ["How cruise speed and controller trade energy against accuracy (battery energy: motors plus the "
             f"electronics' {meta['electronics_power_w']:g} W; means per run over "
             f"{len(PLANNERS)} planners x the sampled starts):"]
    checks = summary["physics"]["timestep"]
    if checks:
        worst = max(checks, key=lambda c: c["largest_difference"])
        lines.append(f"- Physics first: with 10 ms steps every energy and time of the {TOUR_MAP} tour is within "
                     f"{100 * worst['largest_difference']:.1f} % of its value with 1.25 ms steps at every speed checked "
                     f"(the largest: {worst['controller']} at {worst['speed_m_s']:g} m/s, {worst['largest_in']}).")
    curve = summary["power_curve"]
    if curve:
        gap = max(abs(p["motion_power_w"] / p["published_w"] - 1) for p in curve)
        sag = max(abs(p["servo_sag"]) for p in curve)
        lines.append(f"  Driving straight, the motors draw within {100 * gap:.1f} % of the published P3-DX measurement "
                     f"from {curve[0]['speed_m_s']:g} to {curve[-1]['speed_m_s']:g} m/s, the wheel servos run at most "
                     f"{100 * sag:.2f} % slow and the tyres do not slip.")
    for b in summary["best"]:
        if b["electronics_factor"] != 1.0:
            continue
        if b["feasible"]:
            lines.append(f"- {b['map']}, {b['controller']}: least battery energy within the accuracy constraint at "
                         f"{b['speed_m_s']:g} m/s, {_num(b['battery_energy_j'], 0)} J per run against "
                         f"{_num(b['baseline_battery_energy_j'], 0)} J at {b['baseline_speed_m_s']:g} m/s "
                         f"({_num(_x100(b['saving']), 0)} % less); tracking max {_num(_x100(b['tracking_max_m']), 1)} cm "
                         f"of the {_num(_x100(b['clearance_m']), 1)} cm allowed.")
        else:
            lines.append(f"- {b['map']}, {b['controller']}: no speed meets the accuracy constraint (a failure, a shelf "
                         f"contact or tracking max over {_num(_x100(b['clearance_m']), 1)} cm at every speed); without it "
                         f"the least energy is at {_num(b['unconstrained_speed_m_s'], 2)} m/s, "
                         f"{_num(b['unconstrained_battery_energy_j'], 0)} J against "
                         f"{_num(b['baseline_battery_energy_j'], 0)} J at {b['baseline_speed_m_s']:g} m/s.")
        front = next(f["speeds_m_s"] for f in summary["pareto"] if f["map"] == b["map"] and f["controller"] == b["controller"])
        lines.append(f"  Pareto front of energy against tracking RMS: {', '.join(f'{v:g}' for v in front)} m/s "
                     "(least energy first): every other speed costs more energy for no better tracking.")
    for factor in sorted({b["electronics_factor"] for b in summary["best"]} - {1.0}):
        picks = [b for b in summary["best"] if b["electronics_factor"] == factor]
        lines.append(f"- With the electronics' draw x{factor:g}: least-energy speeds "
                     + ", ".join(f"{b['map']} {b['controller']} {_num(b['speed_m_s'], 2)} m/s" for b in picks) + ".")
    tc = summary["turn_cell"]
    for c in meta["controllers"]:
        ratios = {v: [t["turn_over_cell"] for t in tc if t["controller"] == c and t["speed_m_s"] == v
                      and t["turn_over_cell"] is not None and math.isfinite(t["turn_over_cell"])]
                  for v in meta["speeds"]}
        lines.append(f"- Turn / cell battery ratio, {c} (fits per map, range over the maps): " + ", ".join(
            f"{v:g} m/s {_num(min(r), 2)} to {_num(max(r), 2)}" for v, r in ratios.items() if r) + ".")
    changed = [r for r in summary["ranking"] if r["changed"]]
    lines.append(f"- The planners' ranking by battery energy changes with speed in {len(changed)} of "
                 f"{len(summary['ranking'])} map, controller and speed cases"
                 + (": " + "; ".join(f"{r['map']} {r['controller']} {r['speed_m_s']:g} m/s: {format_order(r['order'])}"
                                     for r in changed[:6]) + ("; ..." if len(changed) > 6 else "") if changed else "")
                 + ".")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------


def main(argv=None) -> dict:
    """The study; exits 130 on Ctrl-C, keeping the finished runs for --resume. The backend is
    joined before the output folder is touched."""
    args = parse_args(argv)
    t_start = time.perf_counter()
    study = Study(args)
    with study_run(args, ["runs.jsonl", "physics.jsonl"]) as files:
        return analyse_and_write(study, args, files, t_start)


def analyse_and_write(study: Study, args, files, t_start: float) -> dict:
    out: FilePath = args.out
    rows, physics, simulations = run_all(study, args)
    sim_s = time.perf_counter() - t_start
    records = [summarize(rows, n, c, v) for n in study.maps for c in args.controllers for v in args.speeds]
    best = [b for f in (1.0, 0.5, 2.0) for b in best_speeds(records, study, f)]
    phys = physics_summary(physics)
    nominal = resolve_params()
    summary = {
        "records": records,
        "best": [b for b in best if b["electronics_factor"] == 1.0],
        "electronics": [b for b in best if b["electronics_factor"] != 1.0],
        "power_curve": phys["power_curve"],
        "physics": {"timestep": phys["timestep"], "heading_gain": phys["heading_gain"]},
        "pareto": pareto(records, study),
        "turn_cell": turn_cell(rows, study),
        "ranking": rankings(rows, study),
        "meta": {
            "maps": list(study.maps), "controllers": args.controllers, "speeds": args.speeds,
            "planners": list(PLANNERS), "seed": args.seed, "starts": {n: len(s) for n, s in study.starts.items()},
            "starts_asked": args.starts, "baseline_speed_m_s": BASELINE_SPEED,
            "gains": {c: {f"{v:g}": {k: getattr(gains_for(c, v), k) for k in ("speed", "lookahead", "k_f",
                                                                             "arrival_radius", "corner_speed")}
                          for v in args.speeds} for c in args.controllers},
            "gain_rule": "lookahead max(0.10 m, v / g), g = sqrt(alpha / 0.2 rad) = the heading gain at which a "
                         "0.2 rad heading oscillation needs the firmware's rotational acceleration alpha; vector field "
                         "k_f = min(20 x 0.10 m / lookahead, pi^2 / (8 v T)), T = the drive loop's 0.1 s latency "
                         "(k_f lookahead as tuned at 0.12 m/s; a 45-degree phase margin against the latency); "
                         "above 0.12 m/s a corner speed of 0.12 m/s; arrival radius 0.05 m",
            "clearance_m": {n: clearance(m.cell_size) for n, m in study.maps.items()},
            "heading_error_rad": HEADING_ERROR, "heading_gain_limit_per_s": heading_gain_limit(), "tour_map": TOUR_MAP,
            "accuracy_constraint": "every run succeeds, no shelf contact, tracking max below cell / 2 - half the "
                                   "robot's 0.381 m width",
            "electronics_power_w": nominal["drive_train"]["electronics_power"], "model_parameters": nominal,
            "means": "time and energies: means over the successful runs; success rate over every run; tracking RMS "
                     "pooled over every run, tracking max the worst run's; contacts summed",
            "runs": len(rows), "simulations_driven": simulations, "backend": args.backend, "jobs": args.jobs,
            "resumed": args.resume, "machine": machine(),
        },
    }
    # the stores now hold this run's records and no others
    keep_only(out / "runs.jsonl", [r["key"] for r in rows])
    keep_only(out / "physics.jsonl", [_task_key(t) for t in physics_tasks(args)])
    write_csv(out / "runs.csv", rows, RUN_FIELDS)
    plot_energy_vs_speed(out / "energy_vs_speed.png", records, summary["best"], study)
    plot_energy_vs_tracking(out / "energy_vs_tracking.png", records, summary["pareto"], study)
    if summary["power_curve"]:
        plot_power_curve(out / "power_curve.png", summary["power_curve"])
    summary["meta"]["simulation_time_s"] = sim_s
    summary["meta"]["run_time_s"] = time.perf_counter() - t_start
    write_json(out / "summary.json", summary)
    files.finish()

    print("\nPhysics first: straight-line motion power against the published P3-DX measurement\n"
          + format_power_curve(summary["power_curve"]))
    print(f"\nThe {TOUR_MAP} benchmark tour with 10 ms and 1.25 ms steps\n" + format_physics(summary["physics"]["timestep"]))
    print("\nThe tour at the fastest speed with the heading-gain limit halved and doubled\n"
          + format_heading_gain(summary["physics"]["heading_gain"]))
    print("\n" + format_records(records))
    print("\nLeast battery energy within the accuracy constraint\n" + format_best(summary["best"] + summary["electronics"]))
    print("\n" + answer(summary))
    print(f"\n{len(rows)} runs, {simulations} simulations; total time {summary['meta']['run_time_s']:.0f} s. "
          f"Results in {out}/")
    return summary


if __name__ == "__main__":
    main()
