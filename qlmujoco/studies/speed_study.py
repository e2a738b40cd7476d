"""Section 4.4 answered by physics: at what cruise speed the simulated Pioneer 3-DX spends least
battery energy on a planner's path, what that energy is made of, and what the accuracy asks.

``python -m experiments.speed_study`` drives the paths of the five reward-driven planners (QL, the
greedy Dijkstra, A* and BFS, the exact optimum) from a seeded sample of start poses on each map
with each controller at each cruise speed (``--speeds``, m/s; 0.12, the dissertation's, is always
among them) and each firmware acceleration (``--accelerations``, m/s^2), every run in MuJoCo with
the whole model (`qlmujoco.batch`, the run store of `qlmujoco.runs`). Every speed uses the same
**profiled law** (`qlmujoco.control._Follower`, ``Gains.accel``): its turns come from the robot's
limits, not from the cruise speed (in place at the firmware's 100 deg/s, braked so as to stop at
the new heading within 100 deg/s^2; a corner speed of 100 deg/s x 0.10 m = 0.175 m/s), each
straight is a trapezoid at the firmware's acceleration, and the lookahead and k_f follow the speed
commanded at each moment (`qlmujoco.control._retune`). The firmware's acceleration (the drive
loop's TransAccel = TransDecel) and the profile's are the same value.

Then, per map, controller, acceleration and speed (`records`): success and time-outs over every
run; time and battery energy, means over the successful runs, split into the electronics' draw x
time, cruise, ramps, turning in place and cornering (`qlmujoco.energy.motion_parts`), and the time
split the same way; tracking RMS and max; shelf contacts. The answers:

* ``least_energy``, the headline: per map, controller, acceleration and electronics draw
  (``--electronics-w``; battery = motor energy + draw x time, so no run is repeated), the speed of
  least battery energy among those where every run succeeded, with no accuracy limit;
* ``best``: the same under the accuracy constraint (every run succeeds, none touches a shelf, the
  axle's tracking max stays below ``cell / 2 - half the robot's width``, `clearance`), with where
  the constraint binds; a saving against 0.12 m/s is quoted only where both speeds meet it;
* ``drag``: the least-energy speed with a drag growing as v^2 added (`VISCOUS_BRACKET`, computed
  from each run's integral of the wheels' rim speed squared);
* the Pareto front of energy against tracking RMS (`pareto`), the turn / cell ratio of the fit
  ``battery = a * length + b * turns + c`` (`turn_cell`; "not determined" where the fit is
  degenerate), the planners' ranking by battery energy (`ranking`).

Physics first: the straight-line motion power at 0.1 ... 1.0 m/s against the published P3-DX
measurement (`power_curve`) and the lars_map1 benchmark tour at the slowest, a middle and the
fastest speed with 10 ms and 1.25 ms physics steps (`physics`; a pair where either run failed or
timed out is refused, not compared).

Outputs in ``--out`` (default ``results/speed_study/``): ``runs.jsonl`` (the run store),
``physics.jsonl`` (the physics checks' store), ``runs.csv``, ``summary.json`` (``records``,
``least_energy``, ``best``, ``drag``, ``power_curve``, ``pareto``, ``turn_cell``, ``ranking``,
``electronics``, ``physics``, ``meta``) and the figures ``energy_vs_speed.png`` (the energy's
parts stacked), ``energy_vs_tracking.png``, ``power_curve.png``. It ends by printing the answer in
plain words.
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
from qlmujoco.batch import CONTROLLERS, PART_FIELDS, resolve_params
from qlmujoco.control import (ARRIVAL_RADIUS, K_F, LOOKAHEAD, ROT_VEL_MAX, SPEED, TRANS_ACCEL, Gains,
                              firmware_corner_speed, heading_gain_limit)
from qlmujoco.drive import PIONEER_DRIVE_LOOP
from qlmujoco.evaluate import all_start_poses
from qlmujoco.fits import fit_linear
from qlmujoco.report import write_csv, write_json
from qlmujoco.robot import PIONEER_3DX
from qlmujoco.runs import CODE_HASH, Planning, make_spec, run_specs
from qlmujoco.store import compute, keep_only
from qlmujoco.intervals import wilson_interval

DEFAULT_MAPS = ("lars_map1", "lars_map2", "cba_library")
PLANNERS = ("ql", "dijkstra", "astar", "bfs", "optimal")
DISPLAY = {"ql": "QL", "dijkstra": "Dijkstra", "astar": "A*", "bfs": "BFS", "optimal": "Optimal"}
BASELINE_SPEED = SPEED
"""The dissertation's cruise speed, m/s: always run, the energies are set against it."""
DEFAULT_SPEEDS = (0.12, 0.2, 0.3, 0.45, 0.6, 0.8, 1.0)
MAX_SPEED = math.floor(1000 * PIONEER_3DX.max_wheel_speed * PIONEER_3DX.wheel_radius) / 1000
"""The top speed, m/s, in the firmware's whole mm/s: the wheels' 12.3 rad/s x 0.0975 m = 1.199 m/s
(`robot.PIONEER_3DX`; the P3-DX datasheet's 1.2 m/s, models/pioneer3dx/README.md). The
one source of the figure: every message and page quotes this constant."""
MIN_SPEED = 0.01
"""The slowest cruise speed the study takes, m/s: ARCOS commands speeds in whole mm/s, so below
10 mm/s a speed is off by up to 10 % (and a tour takes hours)."""
MAX_ACCEL = 2.0
"""The largest firmware acceleration the study takes, m/s^2: ARCOS TransAccelTop, 2000 mm/s^2 (the
ceiling of the TransAccel setting; `bender_base` notes quoting the Pioneer 3 Operations Manual)."""
DEFAULT_ACCELERATIONS = (TRANS_ACCEL,)
SENSITIVITY_ACCELERATIONS = (0.3, 0.5, 1.0)
"""The accelerations item 3 asks for (``--accelerations 0.3 0.5 1.0``): 0.3 is a setting of the
robot (ARCOS TransAccel's factory default), not a physical limit."""
DEFAULT_ELECTRONICS = (7.5, 15.0, 30.0)
"""The electronics' draws tried, W: the model's 15 W (an assumption) halved and doubled."""
VISCOUS_BRACKET = (0.0, 1.0, 2.0)
"""Drag growing as v^2, W per (m/s)^2 of each wheel's rim speed (per robot: ``c v^2`` W driving
straight at v), added to the battery energy from each run's ``rim_speed_sq_m2_s``. The fitted
drag is Coulomb only (the published line 0.29 + 7.4 v is straight); a term ``c v^2`` that a
straight-line fit over 0.1 to 1.0 m/s could hide deviates from its best line by about 0.1 c W, so
1 and 2 W s^2/m^2 bracket what measurements good to 0.1 to 0.2 W allow (an assumption: the
published residuals are not available here)."""
DEFAULT_STARTS = 10
POWER_SPEEDS = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""The speeds of the power curve, m/s (the range of the published fit)."""
TOUR_MAP = "lars_map1"
"""The map of the physics checks' tour (`benchmark_physics.targets_in_order_path` from cell (0, 0))."""
PHYSICS_TIMESTEPS = (0.01, 0.00125)
"""The physics steps of the time-step check, s: the model's and one 8 times finer."""
ROBOT_HALF_WIDTH = 0.381 / 2
"""Half the robot's width across the wheels, m (P3-DX datasheet: 381 mm; models/pioneer3dx/README.md)."""
PART_ENERGIES = ("electronics_energy_j", "cruise_energy_j", "ramp_energy_j", "in_place_energy_j", "corner_energy_j")
"""The parts of the battery energy: they add up to it (`qlmujoco.energy.motion_parts`)."""
PART_TIMES = ("cruise_time_s", "ramp_time_s", "in_place_time_s", "corner_time_s")
RECORD_FIELDS = ("map", "controller", "acceleration_m_s2", "electronics_w", "speed_m_s", "runs", "success_rate",
                 "success_low", "success_high", "timed_out", "time_s", "battery_energy_j", "motor_energy_j",
                 "mechanical_energy_j", *PART_ENERGIES, "turn_energy_j", *PART_TIMES, "rim_speed_sq_m2_s",
                 "tracking_rms_m", "tracking_max_m", "shelf_contacts", "lookahead_m", "k_f")
RUN_FIELDS = ("key", "map", "planner", "controller", "acceleration_m_s2", "speed_m_s", "row", "col", "heading", "seed",
              "planned_ok", "forward_moves", "path_length_m", "turns", "in_place_turns", "corner_turns", "success",
              "timed_out", "failure", "time_s", "distance_m", "effort_rad", "mechanical_energy_j", "motor_energy_j",
              "battery_energy_j", *PART_FIELDS, "mean_power_w", "tracking_rms_m",
              "tracking_max_m", "contacts")


def gains_for(controller: str, speed: float, accel: float = TRANS_ACCEL) -> Gains:
    """The gains at cruise ``speed`` (m/s): the profiled law (`qlmujoco.control._Follower`) with the
    firmware's acceleration ``accel`` (m/s^2), the dissertation's 0.10 m lookahead, k_f 20 /m and
    5 cm arrival radius at corners and at low speed (retuned at each call to the speed commanded),
    its turns and corner speed from the firmware's rotational limits, whatever the cruise speed.
    ``controller`` is accepted for symmetry: both laws use the same gains."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose from {sorted(CONTROLLERS)}")
    return Gains(speed=speed, lookahead=LOOKAHEAD, k_f=K_F, arrival_radius=ARRIVAL_RADIUS, accel=accel)


def cruise_gains(speed: float) -> tuple[float, float]:
    """(lookahead m, k_f 1/m) the profiled law uses while cruising at ``speed`` (`control._retune`)."""
    d = max(LOOKAHEAD, speed / heading_gain_limit())
    return d, min(K_F * LOOKAHEAD / d, K_F * SPEED / speed, math.pi**2 / (8.0 * speed * PIONEER_DRIVE_LOOP.latency))


def clearance(cell_size: float) -> float:
    """The tracking error the accuracy constraint allows, m: ``cell / 2 - ROBOT_HALF_WIDTH``, the
    axle's offset at which the robot's side reaches the edge of the cells its path runs through."""
    return cell_size / 2.0 - ROBOT_HALF_WIDTH


def _speed(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speeds must be numbers in m/s, got {text!r}") from None
    if not (math.isfinite(v) and MIN_SPEED <= round(v, 3) <= MAX_SPEED):
        raise argparse.ArgumentTypeError(
            f"--speeds must be from {MIN_SPEED:.3f} to {MAX_SPEED:.3f} m/s (the firmware's whole mm/s up to the "
            f"wheels' top speed), got {text}")
    return round(v, 3)


def _accel(text: str) -> float:
    try:
        a = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--accelerations must be numbers in m/s^2, got {text!r}") from None
    if not (math.isfinite(a) and 0.01 <= round(a, 3) <= MAX_ACCEL):
        raise argparse.ArgumentTypeError(f"--accelerations must be from 0.010 to {MAX_ACCEL:.3f} m/s^2 (ARCOS "
                                         f"TransAccelTop), got {text}")
    return round(a, 3)


def _watts(text: str) -> float:
    try:
        w = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--electronics-w must be numbers in W, got {text!r}") from None
    if not (math.isfinite(w) and 0.0 <= w <= 1000.0):
        raise argparse.ArgumentTypeError(f"--electronics-w must be from 0 to 1000 W, got {text}")
    return w


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("speed_study"), description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", nargs="+", default=list(DEFAULT_MAPS), help="maps (default: %(default)s)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=sorted(CONTROLLERS),
                    help="path followers (default: %(default)s)")
    ap.add_argument("--speeds", nargs="+", type=_speed, default=list(DEFAULT_SPEEDS), metavar="V",
                    help=f"cruise speeds, m/s, {MIN_SPEED:g} to {MAX_SPEED:g} (default: "
                    f"{' '.join(f'{v:g}' for v in DEFAULT_SPEEDS)}); {BASELINE_SPEED:g} is always added")
    ap.add_argument("--accelerations", nargs="+", type=_accel, default=list(DEFAULT_ACCELERATIONS), metavar="A",
                    help="the firmware's translational acceleration = deceleration, m/s^2, and the speed "
                    f"profile's (default: {' '.join(f'{a:g}' for a in DEFAULT_ACCELERATIONS)}; the sensitivity: "
                    f"{' '.join(f'{a:g}' for a in SENSITIVITY_ACCELERATIONS)})")
    ap.add_argument("--electronics-w", nargs="+", type=_watts, default=list(DEFAULT_ELECTRONICS), metavar="W",
                    help="electronics' draws to answer for, W (battery = motor energy + draw x time; default: "
                    f"{' '.join(f'{w:g}' for w in DEFAULT_ELECTRONICS)})")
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
    args.speeds = sorted(set(args.speeds) | {BASELINE_SPEED})
    args.accelerations = sorted(set(args.accelerations))
    args.electronics_w = sorted(set(args.electronics_w) | {nominal_electronics()})
    return args


def nominal_electronics() -> float:
    """The model's electronics draw, W (`energy.DriveTrain.electronics_power`)."""
    return float(resolve_params()["drive_train"]["electronics_power"])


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

    def spec(self, name, planner, controller, speed, accel, start):
        preset = MAP_PRESETS.get(name, "lars2023")
        return make_spec(self.maps[name], planner, controller, start, RewardWeights.preset(preset), schedule=preset,
                         seed=self.args.seed, params=run_params(controller, speed, accel),
                         variant=f"speed {speed:g} accel {accel:g}")

    def specs(self) -> list[tuple]:
        """(spec, speed, acceleration) for every run."""
        a = self.args
        return [(self.spec(n, p, c, v, acc, s), v, acc) for n in self.maps for c in a.controllers
                for acc in a.accelerations for v in a.speeds for p in PLANNERS for s in self.starts[n]]


def run_params(controller: str, speed: float, accel: float) -> dict:
    """A run's model parameters: the profiled law's gains, and the drive loop's translational
    acceleration and deceleration set to ``accel`` (m/s^2) too."""
    gains = gains_for(controller, speed, accel)
    return resolve_params({"controller": {f: getattr(gains, f) for f in Gains.__dataclass_fields__},
                           "drive_loop": {"linear_accel": accel, "linear_decel": accel}})


def physics_task(task: tuple) -> dict:
    """One physics check (module level, for the backends): ``("power", speed)``, the straight-line
    motion power with and without the gearmotors' drag; ``("tour", map, controller, speed,
    timestep, acceleration)``, the benchmark tour (`TOUR_MAP`)."""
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

    _, tour_map, controller, speed, timestep, accel = task
    grid_map = load_map(tour_map)
    path = targets_in_order_path(grid_map, Pose(0, 0, 0))
    model = compile_scene(grid_map, start=path.start, timestep=timestep)
    gains = gains_for(controller, speed, accel)
    loop = replace(PIONEER_DRIVE_LOOP, linear_accel=accel, linear_decel=accel)
    r = simulate(grid_map, path, gains.controller(controller), model=model, drive_loop=loop)
    return {"controller": controller, "speed_m_s": speed, "timestep_s": timestep, "acceleration_m_s2": accel,
            "success": bool(r.success), "failure": r.failure or "", "timed_out": _timed_out(r.failure),
            "time_s": r.time, "effort_rad": r.effort, "mechanical_energy_j": r.mechanical_energy,
            "motor_energy_j": r.motor_energy, "battery_energy_j": r.battery_energy,
            "tracking_rms_m": r.tracking_rms, "tracking_max_m": r.tracking_max}


def _timed_out(failure) -> bool:
    """Whether a run's failure is its time limit (`simulate`: "time limit ... reached")."""
    return bool(failure) and "time limit" in str(failure)


def physics_tasks(args) -> list[tuple]:
    """The power curve's speeds; the tour with each controller at the slowest, a middle and the
    fastest speed, at each of `PHYSICS_TIMESTEPS`, at the first acceleration."""
    speeds = sorted({args.speeds[0], args.speeds[len(args.speeds) // 2], args.speeds[-1]})
    accel = args.accelerations[0]
    return ([("power", v) for v in POWER_SPEEDS]
            + [("tour", TOUR_MAP, c, v, dt, accel) for c in args.controllers for v in speeds
               for dt in PHYSICS_TIMESTEPS])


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
    stored = run_specs([s for s, _, _ in specs], args.out / "runs.jsonl", planning=study.planning,
                       resume=args.resume, progress=runs_progress, **common)
    bar.close()
    nan_parts = dict.fromkeys(PART_FIELDS, math.nan)
    rows = [{**nan_parts, **r, "speed_m_s": v, "acceleration_m_s2": acc, "timed_out": _timed_out(r["failure"])}
            for r, (_, v, acc) in zip(stored, specs)]
    return rows, physics, bar.simulations


# ----------------------------------------------------------------------------------------------
# Analysis


def _select(rows, **where):
    return [r for r in rows if all(r[k] == v for k, v in where.items())]


def wilson(successes: int, n: int) -> tuple[float, float]:
    """The 95 % Wilson score interval of a rate (`qlmujoco.intervals.wilson_interval`); (NaN, NaN) for n = 0."""
    return wilson_interval(successes, n)


def summarize(rows: list[dict], name: str, controller: str, speed: float, accel: float,
              electronics_w: float | None = None) -> dict:
    """One record: success (with its 95 % interval) and time-outs over every run; time, energies
    and their parts: means over the successful runs, the electronics' at ``electronics_w`` W
    (None: the model's; battery = motor + draw x time); tracking RMS pooled over every run with a
    finite one, tracking max the worst run's; contacts summed (a run stops at its first)."""
    mine = _select(rows, map=name, controller=controller, speed_m_s=speed, acceleration_m_s2=accel)
    ok = [r for r in mine if r["success"]]
    rms = [r["tracking_rms_m"] for r in mine if math.isfinite(r["tracking_rms_m"])]
    worst = [r["tracking_max_m"] for r in mine if math.isfinite(r["tracking_max_m"])]
    low, high = wilson(len(ok), len(mine))
    draw = nominal_electronics() if electronics_w is None else electronics_w
    lookahead, k_f = cruise_gains(speed)
    rec = {"map": name, "controller": controller, "acceleration_m_s2": accel, "electronics_w": draw,
           "speed_m_s": speed, "runs": len(mine), "success_rate": len(ok) / len(mine) if mine else math.nan,
           "success_low": low, "success_high": high, "timed_out": sum(bool(r["timed_out"]) for r in mine),
           "tracking_rms_m": math.sqrt(float(np.mean(np.square(rms)))) if rms else math.nan,
           "tracking_max_m": max(worst) if worst else math.nan,
           "shelf_contacts": int(sum(r["contacts"] for r in mine)), "lookahead_m": lookahead,
           "k_f": k_f if controller == "vector_field" else math.nan}
    keys = ("time_s", "motor_energy_j", "mechanical_energy_j", *PART_ENERGIES[1:], "turn_energy_j", *PART_TIMES,
            "rim_speed_sq_m2_s")
    for k in keys:
        rec[k] = mean_sd(r[k] for r in ok)[0]
    rec["electronics_energy_j"] = draw * rec["time_s"]
    rec["battery_energy_j"] = rec["motor_energy_j"] + rec["electronics_energy_j"]
    return {k: rec[k] for k in RECORD_FIELDS}


def feasible(record: dict, allowed: float) -> bool:
    """The accuracy constraint: every run succeeded, no shelf contact, tracking max below ``allowed`` m."""
    return (record["success_rate"] == 1.0 and record["shelf_contacts"] == 0
            and math.isfinite(record["tracking_max_m"]) and record["tracking_max_m"] < allowed)


def _groups(records: list[dict]) -> dict:
    """Records by (map, controller, acceleration, electronics), each list by speed."""
    out: dict = {}
    for r in records:
        out.setdefault((r["map"], r["controller"], r["acceleration_m_s2"], r["electronics_w"]), []).append(r)
    return {k: sorted(v, key=lambda r: r["speed_m_s"]) for k, v in out.items()}


def least_energy(records: list[dict], viscous: float = 0.0) -> list[dict]:
    """The headline, with no accuracy limit: per map, controller, acceleration and electronics
    draw, the speed of least battery energy among those where every run succeeded (a mean over
    successful runs alone would hide failures), plus ``viscous`` W s^2/m^2 x ``rim_speed_sq_m2_s``
    (`VISCOUS_BRACKET`); ``at_top`` where it is the fastest speed run (the minimum may lie beyond)."""
    out = []
    for (name, c, acc, w), mine in _groups(records).items():
        def battery(r):
            return r["battery_energy_j"] + viscous * r["rim_speed_sq_m2_s"]

        ok = [r for r in mine if r["success_rate"] == 1.0 and math.isfinite(battery(r))]
        pick = min(ok, key=battery) if ok else None
        base = next((r for r in mine if r["speed_m_s"] == BASELINE_SPEED), None)
        out.append({"map": name, "controller": c, "acceleration_m_s2": acc, "electronics_w": w,
                    "viscous_w_s2_m2": viscous, "determined": pick is not None,
                    "speed_m_s": pick["speed_m_s"] if pick else math.nan,
                    "battery_energy_j": battery(pick) if pick else math.nan,
                    "at_top": bool(pick) and pick["speed_m_s"] == mine[-1]["speed_m_s"],
                    "baseline_battery_energy_j": battery(base) if base else math.nan,
                    "saving": 1.0 - battery(pick) / battery(base) if pick and base and base["success_rate"] == 1.0
                    else math.nan,
                    "failed_speeds_m_s": [r["speed_m_s"] for r in mine if r["success_rate"] != 1.0]})
    return out


def best_speeds(records: list[dict], study: Study) -> list[dict]:
    """The second answer, under the accuracy constraint (`feasible`, the limit named in
    ``limit``): per map, controller, acceleration and electronics draw, the least-energy speed that
    meets it, the speeds where it binds (all runs succeeded, yet a contact or a tracking max over
    the clearance), and the saving against `BASELINE_SPEED` only where both meet it."""
    out = []
    for (name, c, acc, w), mine in _groups(records).items():
        allowed = clearance(study.maps[name].cell_size)
        base = next(r for r in mine if r["speed_m_s"] == BASELINE_SPEED)
        ok = [r for r in mine if feasible(r, allowed) and math.isfinite(r["battery_energy_j"])]
        pick = min(ok, key=lambda r: r["battery_energy_j"]) if ok else None
        both = pick is not None and feasible(base, allowed)
        out.append({"map": name, "controller": c, "acceleration_m_s2": acc, "electronics_w": w,
                    "limit": f"every run succeeds, no shelf contact, tracking max < {100 * allowed:.2f} cm "
                             f"(cell / 2 - half the robot's width)",
                    "clearance_m": allowed, "feasible": pick is not None,
                    "speed_m_s": pick["speed_m_s"] if pick else math.nan,
                    "battery_energy_j": pick["battery_energy_j"] if pick else math.nan,
                    "tracking_max_m": pick["tracking_max_m"] if pick else math.nan,
                    "binds_at_m_s": [r["speed_m_s"] for r in mine if r["success_rate"] == 1.0 and not feasible(r, allowed)],
                    "baseline_speed_m_s": BASELINE_SPEED, "baseline_battery_energy_j": base["battery_energy_j"],
                    "baseline_feasible": feasible(base, allowed),
                    "saving": 1.0 - pick["battery_energy_j"] / base["battery_energy_j"] if both else math.nan})
    return out


def pareto(records: list[dict], study: Study) -> list[dict]:
    """Per map, controller and acceleration (the model's electronics), the speeds on the front of
    battery energy against tracking RMS (no other speed has both less), least energy first."""
    out = []
    draw = nominal_electronics()
    for (name, c, acc, w), pts in _groups(records).items():
        if w != draw:
            continue
        pts = [r for r in pts if math.isfinite(r["battery_energy_j"]) and math.isfinite(r["tracking_rms_m"])]
        front = [r for r in pts if not any(
            (o["battery_energy_j"] <= r["battery_energy_j"] and o["tracking_rms_m"] <= r["tracking_rms_m"])
            and (o["battery_energy_j"] < r["battery_energy_j"] or o["tracking_rms_m"] < r["tracking_rms_m"])
            for o in pts)]
        out.append({"map": name, "controller": c, "acceleration_m_s2": acc,
                    "speeds_m_s": [r["speed_m_s"] for r in sorted(front, key=lambda r: r["battery_energy_j"])]})
    return out


def fit_verdict(fit: dict, per_metre: str = "a", per_turn: str = "b") -> str | None:
    """Why a fit of battery = a * length + b * turns + c determines no turn / cell ratio, or None:
    fewer points than parameters (or collinear columns), a negative or zero energy per metre, or a
    zero-width interval (a perfect fit through too few distinct paths: no error estimate)."""
    if "note" in fit:
        return fit["note"]
    a, b = fit["coef"][per_metre], fit["coef"][per_turn]
    if not all(math.isfinite(v) for v in (a["value"], b["value"], b["low"], b["high"])):
        return "not finite"
    if a["value"] <= 0:
        return f"energy per metre {a['value']:.3g} J/m is not positive"
    if b["high"] - b["low"] <= 1e-9 * max(1.0, abs(b["value"])):
        return "zero-width interval"
    return None


def turn_cell(rows: list[dict], study: Study) -> list[dict]:
    """Per map, controller, acceleration and speed: battery = a * length + b * turns + c over the
    successful runs, and the turn / cell ratio b / (a * cell); None with ``not_determined`` saying
    why where the fit is degenerate (`fit_verdict`)."""
    out = []
    for name, m in study.maps.items():
        for c in study.args.controllers:
            for acc in study.args.accelerations:
                for v in study.args.speeds:
                    ok = [r for r in _select(rows, map=name, controller=c, speed_m_s=v, acceleration_m_s2=acc)
                          if r["success"]]
                    fit = fit_linear({"a": [r["path_length_m"] for r in ok], "b": [r["turns"] for r in ok]},
                                     [r["battery_energy_j"] for r in ok])
                    why = fit_verdict(fit)
                    a, b = fit["coef"]["a"]["value"], fit["coef"]["b"]["value"]
                    out.append({"map": name, "controller": c, "acceleration_m_s2": acc, "speed_m_s": v,
                                "runs": fit["n"], "not_determined": why,
                                "j_per_m": None if why else a, "j_per_turn": None if why else b,
                                "j_per_turn_low": None if why else fit["coef"]["b"]["low"],
                                "j_per_turn_high": None if why else fit["coef"]["b"]["high"],
                                "turn_over_cell": None if why else b / (a * m.cell_size)})
    return out


def rankings(rows: list[dict], study: Study) -> list[dict]:
    """Per map, controller, acceleration and speed: the planners by mean battery energy over the
    starts where all of them succeeded, and whether the order differs from `BASELINE_SPEED`'s."""
    out = []
    for name in study.maps:
        for c in study.args.controllers:
            for acc in study.args.accelerations:
                sel = {v: _select(rows, map=name, controller=c, speed_m_s=v, acceleration_m_s2=acc)
                       for v in study.args.speeds}
                base = ranking(sel[BASELINE_SPEED], PLANNERS)["order"]
                for v in study.args.speeds:
                    r = ranking(sel[v], PLANNERS)
                    out.append({"map": name, "controller": c, "acceleration_m_s2": acc, "speed_m_s": v,
                                "starts": r["starts"], "order": r["order"], "changed": r["order"] != base})
    return out


def timestep_check(coarse: dict, fine: dict) -> dict:
    """The time-step comparison of one tour: refused (``compared`` False, ``refused`` saying why)
    where either run failed or timed out, since two time-outs agree by construction; else the
    largest relative difference of time, effort and energies between the two."""
    out = {"controller": coarse["controller"], "speed_m_s": coarse["speed_m_s"], "coarse": coarse, "fine": fine}
    bad = [f"{which} {r['failure'] or 'failed'}" for which, r in (("10 ms:", coarse), ("1.25 ms:", fine))
           if not r["success"] or r.get("timed_out")]
    if bad:
        return {**out, "compared": False, "refused": "; ".join(bad), "largest_difference": math.nan,
                "largest_in": "", "tracking_max_difference_m": math.nan}
    diffs = {k: abs(coarse[k] - fine[k]) / abs(fine[k]) for k in
             ("time_s", "effort_rad", "mechanical_energy_j", "motor_energy_j", "battery_energy_j") if fine[k]}
    worst = max(diffs, key=diffs.get)
    return {**out, "compared": True, "refused": "", "largest_difference": diffs[worst], "largest_in": worst,
            "tracking_max_difference_m": coarse["tracking_max_m"] - fine["tracking_max_m"]}


def physics_summary(physics: list[dict]) -> dict:
    """The power curve, and per controller and speed the tour at both time steps (`timestep_check`)."""
    curve = sorted([p for p in physics if "motion_power_w" in p], key=lambda p: p["speed_m_s"])
    tours = [p for p in physics if "timestep_s" in p]
    checks = []
    for c in sorted({p["controller"] for p in tours}):
        for v in sorted({p["speed_m_s"] for p in tours if p["controller"] == c}):
            by_dt = {p["timestep_s"]: p for p in tours if p["controller"] == c and p["speed_m_s"] == v}
            coarse, fine = by_dt.get(PHYSICS_TIMESTEPS[0]), by_dt.get(PHYSICS_TIMESTEPS[1])
            if coarse and fine:
                checks.append(timestep_check(coarse, fine))
    return {"power_curve": curve, "timestep": checks, "heading_gain": []}


# ----------------------------------------------------------------------------------------------
# Figures


PART_LABELS = {"electronics_energy_j": "electronics x time", "cruise_energy_j": "motors: cruise",
               "ramp_energy_j": "motors: ramps", "in_place_energy_j": "motors: turning in place",
               "corner_energy_j": "motors: corners"}


def plot_energy_vs_speed(path, records, least, study) -> None:
    """Battery energy per run against the cruise speed, its parts stacked (`PART_ENERGIES`), one
    panel per map and controller at the first acceleration and the model's electronics; the
    other accelerations as lines; the least-energy speed ringed."""
    plt = pyplot()
    maps, ctrls = list(study.maps), study.args.controllers
    draw, acc0 = nominal_electronics(), study.args.accelerations[0]
    fig, axes = plt.subplots(len(ctrls), len(maps), figsize=(4.6 * len(maps), 3.6 * len(ctrls)), dpi=110,
                             squeeze=False, sharex=True)
    for i, c in enumerate(ctrls):
        for j, name in enumerate(maps):
            ax = axes[i][j]
            groups = _groups([r for r in records if r["map"] == name and r["controller"] == c and r["electronics_w"] == draw])
            mine = groups.get((name, c, acc0, draw), [])
            xs = [r["speed_m_s"] for r in mine]
            ax.stackplot(xs, *[[r[k] for r in mine] for k in PART_ENERGIES], labels=[PART_LABELS[k] for k in PART_ENERGIES],
                         alpha=0.75)
            styles = iter(["s--", "^:", "v-.", "d--"])
            for (_, _, acc, _), rs in sorted(groups.items()):
                rs = [r for r in rs if r["success_rate"] == 1.0]  # a mean over the successful runs alone hides failures
                ax.plot([r["speed_m_s"] for r in rs], [r["battery_energy_j"] for r in rs],
                        "o-" if acc == acc0 else next(styles), ms=3, color="k", alpha=1.0 if acc == acc0 else 0.55,
                        label=f"battery, {acc:g} m/s^2 (speeds where every run succeeded)")
            pick = next((b for b in least if b["map"] == name and b["controller"] == c and b["acceleration_m_s2"] == acc0
                         and b["electronics_w"] == draw and b["determined"]), None)
            if pick:
                ax.plot([pick["speed_m_s"]], [pick["battery_energy_j"]], "o", ms=12, mfc="none", color="r")
            ax.set_title(f"{name}, {c} ({len(study.starts[name])} starts x {len(PLANNERS)} planners; ring: least)",
                         fontsize=8)
            ax.set_ylabel("battery energy per run (J)")
            ax.grid(alpha=0.3)
            if i == len(ctrls) - 1:
                ax.set_xlabel("cruise speed (m/s)")
    axes[0][0].legend(fontsize=6, loc="upper right")
    save_figure(fig, path)


def plot_energy_vs_tracking(path, records, fronts, study) -> None:
    """Battery energy against tracking RMS, one panel per map, each speed a point (its label in
    m/s), the Pareto front joined; hollow: the run set misses the accuracy constraint. At the
    first acceleration and the model's electronics."""
    plt = pyplot()
    maps = list(study.maps)
    draw, acc0 = nominal_electronics(), study.args.accelerations[0]
    fig, axes = plt.subplots(1, len(maps), figsize=(4.6 * len(maps), 4.0), dpi=110, squeeze=False)
    for j, name in enumerate(maps):
        ax = axes[0][j]
        allowed = clearance(study.maps[name].cell_size)
        for c in study.args.controllers:
            mine = [r for r in records if r["map"] == name and r["controller"] == c and r["electronics_w"] == draw
                    and r["acceleration_m_s2"] == acc0 and math.isfinite(r["battery_energy_j"])]
            colour = None
            for r in mine:
                ok = feasible(r, allowed)
                dot = ax.plot([100 * r["tracking_rms_m"]], [r["battery_energy_j"]], "o", ms=6, color=colour,
                              mfc=None if ok else "none")[0]
                colour = dot.get_color()
                ax.annotate(f"{r['speed_m_s']:g}", (100 * r["tracking_rms_m"], r["battery_energy_j"]), fontsize=6,
                            xytext=(3, 3), textcoords="offset points")
            front = next((f["speeds_m_s"] for f in fronts if f["map"] == name and f["controller"] == c
                          and f["acceleration_m_s2"] == acc0), [])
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
    """Per map, controller, acceleration and speed at the model's electronics: success over every
    run, time-outs, time and energy with their parts (means over the successful runs), tracking."""
    draw = nominal_electronics()
    return markdown_table(
        ["map", "controller", "accel (m/s²)", "speed (m/s)", "runs", "success % [95 % CI]", "timed out", "time (s)",
         "battery (J)", "electronics (J)", "cruise (J)", "ramps (J)", "in place (J)", "corners (J)",
         "time cruise / ramps / in place / corners (s)", "track RMS (cm)", "track max (cm)", "contacts"],
        [[r["map"], r["controller"], f"{r['acceleration_m_s2']:g}", f"{r['speed_m_s']:g}", r["runs"],
          f"{_num(_x100(r['success_rate']))} [{_num(_x100(r['success_low']), 0)}, {_num(_x100(r['success_high']), 0)}]",
          r["timed_out"], _num(r["time_s"]), _num(r["battery_energy_j"], 0), _num(r["electronics_energy_j"], 0),
          _num(r["cruise_energy_j"]), _num(r["ramp_energy_j"]), _num(r["in_place_energy_j"]), _num(r["corner_energy_j"]),
          " / ".join(_num(r[k]) for k in PART_TIMES), _num(_x100(r["tracking_rms_m"]), 2),
          _num(_x100(r["tracking_max_m"]), 2), r["shelf_contacts"]]
         for r in records if r.get("electronics_w", draw) == draw])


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
          f"{100 * c['largest_difference']:.2f} % ({c['largest_in']})" if c.get("compared", True)
          else f"not compared: {c['refused']}"] for c in checks])


def format_least(least: list[dict]) -> str:
    return markdown_table(
        ["map", "controller", "accel (m/s²)", "electronics (W)", "drag c v² (W s²/m²)", "least-energy speed (m/s)",
         "battery (J)", "at 0.12 m/s (J)", "saving", "speeds with a failed run"],
        [[b["map"], b["controller"], f"{b['acceleration_m_s2']:g}", f"{b['electronics_w']:g}",
          f"{b['viscous_w_s2_m2']:g}",
          (_num(b["speed_m_s"], 2) + (" (the fastest run)" if b["at_top"] else "")) if b["determined"]
          else "not determined", _num(b["battery_energy_j"], 0), _num(b["baseline_battery_energy_j"], 0),
          f"{_num(_x100(b['saving']), 0)} %", ", ".join(f"{v:g}" for v in b["failed_speeds_m_s"]) or "-"]
         for b in least])


def format_best(best: list[dict]) -> str:
    best = [b for b in best if "binds_at_m_s" in b]  # a summary from before the profiled law has none
    return markdown_table(
        ["map", "controller", "accel (m/s²)", "electronics (W)", "least-energy speed within the limit (m/s)",
         "battery (J)", "at 0.12 m/s (J)", "saving (both within the limit)", "tracking max (cm)", "clearance (cm)",
         "the limit binds at (m/s)"],
        [[b["map"], b["controller"], f"{b['acceleration_m_s2']:g}", f"{b['electronics_w']:g}",
          _num(b["speed_m_s"], 2) if b["feasible"] else "none", _num(b["battery_energy_j"], 0),
          _num(b["baseline_battery_energy_j"], 0) + ("" if b["baseline_feasible"] else " (misses the limit)"),
          f"{_num(_x100(b['saving']), 0)} %" if math.isfinite(b["saving"]) else "-",
          _num(_x100(b["tracking_max_m"]), 2), _num(_x100(b["clearance_m"]), 2),
          ", ".join(f"{v:g}" for v in b["binds_at_m_s"]) or "nowhere"] for b in best])


def format_turn_cell(rows: list[dict]) -> str:
    return markdown_table(
        ["map", "controller", "accel (m/s²)", "speed (m/s)", "runs", "J per m", "J per turn [95 % CI]", "turn / cell"],
        [[t["map"], t["controller"], f"{t['acceleration_m_s2']:g}", f"{t['speed_m_s']:g}", t["runs"],
          _num(t["j_per_m"], 2), f"{_num(t['j_per_turn'], 1)} [{_num(t['j_per_turn_low'], 1)}, "
          f"{_num(t['j_per_turn_high'], 1)}]" if not t["not_determined"] else "-",
          _num(t["turn_over_cell"], 2) if not t["not_determined"] else f"not determined: {t['not_determined']}"]
         for t in rows])


def answer(summary: dict) -> str:
    """The study's answer in plain words."""
    meta = summary["meta"]
    draw = meta.get("electronics_power_w", 15.0)
    lines = ["What speed a Pioneer should cruise at (battery energy: motors plus the electronics' draw; means per "
             f"run over {len(PLANNERS)} planners x the sampled starts; the profiled law at every speed):"]
    checks = summary["physics"]["timestep"]
    compared = [c for c in checks if c.get("compared", True)]
    if compared:
        worst = max(compared, key=lambda c: c["largest_difference"])
        lines.append(f"- Physics first: with 10 ms steps every energy and time of the {meta.get('tour_map', TOUR_MAP)} "
                     f"tour is within {100 * worst['largest_difference']:.1f} % of its value with 1.25 ms steps at "
                     f"{len(compared)} of {len(checks)} speed and controller pairs (the largest: {worst['controller']} "
                     f"at {worst['speed_m_s']:g} m/s, {worst['largest_in']}).")
    for c in checks:
        if not c.get("compared", True):
            lines.append(f"  Not compared, {c['controller']} at {c['speed_m_s']:g} m/s: {c['refused']}.")
    curve = summary["power_curve"]
    if curve:
        gap = max(abs(p["motion_power_w"] / p["published_w"] - 1) for p in curve)
        lines.append(f"  Driving straight, the motors draw within {100 * gap:.1f} % of the published P3-DX measurement "
                     f"from {curve[0]['speed_m_s']:g} to {curve[-1]['speed_m_s']:g} m/s.")
    if "least_energy" not in summary:  # a summary written before the profiled law
        return "\n".join(lines + ["- (A summary from before the profiled law: run the study again for the answer.)"])
    for b in summary["least_energy"]:
        if b["electronics_w"] != draw or b["viscous_w_s2_m2"] != 0.0:
            continue
        where = f"{b['map']}, {b['controller']}, {b['acceleration_m_s2']:g} m/s^2"
        if not b["determined"]:
            lines.append(f"- {where}: least energy not determined (a run failed at every speed).")
            continue
        lines.append(f"- For energy, {where}: {b['speed_m_s']:g} m/s"
                     + (" (the fastest run: the minimum may lie beyond)" if b["at_top"] else "")
                     + f", {_num(b['battery_energy_j'], 0)} J per run against {_num(b['baseline_battery_energy_j'], 0)} J "
                     f"at 0.12 m/s ({_num(_x100(b['saving']), 0)} % less).")
    for b in summary["best"]:
        if b["electronics_w"] != draw:
            continue
        where = f"{b['map']}, {b['controller']}, {b['acceleration_m_s2']:g} m/s^2"
        if b["feasible"]:
            lines.append(f"  For energy and accuracy ({b['limit']}): {b['speed_m_s']:g} m/s, tracking max "
                         f"{_num(_x100(b['tracking_max_m']), 1)} cm; the limit binds at "
                         + (", ".join(f"{v:g}" for v in b["binds_at_m_s"]) + " m/s" if b["binds_at_m_s"] else "no speed run")
                         + ".")
        else:
            lines.append(f"  {where}: no speed meets the accuracy limit ({b['limit']}).")
    for w in sorted({b["electronics_w"] for b in summary["least_energy"]} - {draw}):
        picks = [b for b in summary["least_energy"] if b["electronics_w"] == w and b["viscous_w_s2_m2"] == 0.0]
        lines.append(f"- With electronics at {w:g} W: least-energy speeds "
                     + ", ".join(f"{b['map']} {b['controller']} {b['acceleration_m_s2']:g} m/s^2 "
                                 f"{_num(b['speed_m_s'], 2)} m/s" for b in picks) + ".")
    for c in sorted({b["viscous_w_s2_m2"] for b in summary["drag"]} - {0.0}):
        picks = [b for b in summary["drag"] if b["viscous_w_s2_m2"] == c]
        lines.append(f"- With a drag of {c:g} v^2 W added: least-energy speeds "
                     + ", ".join(f"{b['map']} {b['controller']} {b['acceleration_m_s2']:g} m/s^2 "
                                 f"{_num(b['speed_m_s'], 2)} m/s" for b in picks) + ".")
    tc = summary["turn_cell"]
    undetermined = [t for t in tc if t["not_determined"]]
    if undetermined:
        lines.append(f"- Turn / cell ratio not determined in {len(undetermined)} of {len(tc)} fits "
                     f"({undetermined[0]['not_determined']}, ...).")
    changed = [r for r in summary["ranking"] if r["changed"]]
    lines.append(f"- The planners' ranking by battery energy changes with speed in {len(changed)} of "
                 f"{len(summary['ranking'])} cases"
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
    records = [summarize(rows, n, c, v, acc, w) for n in study.maps for c in args.controllers
               for acc in args.accelerations for w in args.electronics_w for v in args.speeds]
    draw = nominal_electronics()
    least = least_energy(records)
    best = best_speeds(records, study)
    drag = [b for c in VISCOUS_BRACKET[1:] for b in least_energy([r for r in records if r["electronics_w"] == draw], c)]
    phys = physics_summary(physics)
    nominal = resolve_params()
    summary = {
        "records": records,
        "least_energy": least,
        "best": [b for b in best if b["electronics_w"] == draw],
        "electronics": [b for b in best if b["electronics_w"] != draw],
        "drag": drag,
        "power_curve": phys["power_curve"],
        "physics": {"timestep": phys["timestep"], "heading_gain": phys["heading_gain"]},
        "pareto": pareto(records, study),
        "turn_cell": turn_cell(rows, study),
        "ranking": rankings(rows, study),
        "meta": {
            "maps": list(study.maps), "controllers": args.controllers, "speeds": args.speeds,
            "accelerations_m_s2": args.accelerations, "electronics_w": args.electronics_w,
            "planners": list(PLANNERS), "seed": args.seed, "starts": {n: len(s) for n, s in study.starts.items()},
            "starts_asked": args.starts, "baseline_speed_m_s": BASELINE_SPEED, "max_speed_m_s": MAX_SPEED,
            "gains": {f"{v:g}": dict(zip(("lookahead_m", "k_f"), cruise_gains(v))) for v in args.speeds},
            "gain_rule": "the profiled law (control.Gains.accel) at every speed: turns in place at the firmware's "
                         f"{math.degrees(ROT_VEL_MAX):g} deg/s braked to stop within its rotational acceleration, "
                         f"corner speed {firmware_corner_speed():.3f} m/s (that rate x 0.10 m), a trapezoid along each "
                         "straight at the firmware's acceleration, lookahead max(0.10 m, v / 2.95 /s) and vector-field "
                         "k_f min(20 x 0.10 m / lookahead, 20 x 0.12 m/s / v, pi^2 / (8 v 0.1 s)) at the speed "
                         "commanded; arrival 0.05 m",
            "clearance_m": {n: clearance(m.cell_size) for n, m in study.maps.items()}, "tour_map": TOUR_MAP,
            "accuracy_constraint": "every run succeeds, no shelf contact, tracking max below cell / 2 - half the "
                                   "robot's 0.381 m width",
            "viscous_bracket_w_s2_m2": list(VISCOUS_BRACKET),
            "electronics_power_w": draw, "model_parameters": nominal,
            "means": "time and energies: means over the successful runs; success rate (95 % Wilson interval) and "
                     "time-outs over every run; tracking RMS pooled over every run, tracking max the worst run's; "
                     "contacts summed",
            "runs": len(rows), "simulations_driven": simulations, "backend": args.backend, "jobs": args.jobs,
            "resumed": args.resume, "machine": machine(),
        },
    }
    # the stores now hold this run's records and no others
    keep_only(out / "runs.jsonl", [r["key"] for r in rows])
    keep_only(out / "physics.jsonl", [_task_key(t) for t in physics_tasks(args)])
    write_csv(out / "runs.csv", rows, RUN_FIELDS)
    plot_energy_vs_speed(out / "energy_vs_speed.png", records, least, study)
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
    print("\n" + format_records(records))
    print("\nThe least-energy speed, no accuracy limit\n" + format_least(least + drag))
    print("\nThe least-energy speed within the accuracy limit\n" + format_best(summary["best"] + summary["electronics"]))
    print("\nTurn / cell battery ratio of the per-speed fits\n" + format_turn_cell(summary["turn_cell"]))
    print("\n" + answer(summary))
    print(f"\n{len(rows)} runs, {simulations} simulations; total time {summary['meta']['run_time_s']:.0f} s. "
          f"Results in {out}/")
    return summary


if __name__ == "__main__":
    main()
