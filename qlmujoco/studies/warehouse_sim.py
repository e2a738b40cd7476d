"""The warehouse study's MuJoCo window: ``--simulate`` (``--sim-robots``, ``--sim-steps``, ``--video``).

For each method of the study, one more lifelong run with ``--sim-robots`` robots (the first of the
problem's agents) over ``--sim-steps`` steps, planned with grid4 moves whatever the study's action
model (the Pioneer's turns in place are the follower's business, not the plan's), seed
``--first-seed``, the study's time limit; the whole fleet of that run is then driven in MuJoCo
through its action dependency graph (`qlmujoco.warehouse.sim`, `qlmujoco.warehouse.adg`). Its
record is the lifelong run's plus ``sim_robots``, ``sim_steps``, ``robot_contacts``,
``shelf_contacts``, ``delay_steps`` and the rest of `qlmujoco.warehouse.sim.simulate_window`'s
figures; the records go into ``summary.json`` as ``sim_records`` and into ``sim.json``. With
``--video FILE.mp4`` the first method's run is also rendered (a time-lapse, `sim.VIDEO_FPS` and
`sim.VIDEO_SPEEDUP`). ``--sim-schedule clock`` drives the same plan by the plan's clock instead of
the graph (the comparison without it).

Bad values are refused in one line before any work: any ``--sim-*`` or ``--video`` without
``--simulate``, more robots in MuJoCo than the study's largest fleet, a window longer than the
study's runs, a problem that is not a grid, a video path that is not a writable ``.mp4`` file, no
OpenGL context for the video.
"""

from __future__ import annotations

import math
import time
from pathlib import Path as FilePath

import numpy as np

from .common import check_video_path, count

DEFAULT_SIM_ROBOTS = 20
DEFAULT_SIM_STEPS = 200
SIM_FIELDS = ("sim_robots", "sim_steps", "robot_contacts", "delay_steps")


def add_sim_options(ap) -> None:
    """The window's options (module docstring)."""
    ap.add_argument("--simulate", action="store_true",
                    help="also drive one lifelong run per method in MuJoCo through an action dependency graph")
    ap.add_argument("--sim-robots", type=count("--sim-robots"), default=None,
                    help=f"robots of the simulated run (default {DEFAULT_SIM_ROBOTS}, at most the largest --robots)")
    ap.add_argument("--sim-steps", type=count("--sim-steps"), default=None,
                    help=f"steps of the simulated run (default {DEFAULT_SIM_STEPS}, at most --steps)")
    ap.add_argument("--sim-schedule", choices=("adg", "clock"), default=None,
                    help="adg (default): the action dependency graph; clock: the plan's clock, no graph")
    ap.add_argument("--video", type=FilePath, default=None, help="with --simulate: a video of the first method's run (.mp4)")


def check_sim_options(ap, args) -> None:
    """Refuse bad window options in one line (module docstring); fills in the defaults."""
    given = [o for o, v in (("--sim-robots", args.sim_robots), ("--sim-steps", args.sim_steps),
                            ("--sim-schedule", args.sim_schedule), ("--video", args.video)) if v is not None]
    if not args.simulate:
        if given:
            ap.error(f"{given[0]} needs --simulate")
        return
    problem, largest = args.problem_obj, max(args.robots)
    if problem.height == 0:
        ap.error(f"--simulate: {args.problem} is not a grid (the MuJoCo window needs cells)")
    if args.sim_robots is None:
        args.sim_robots = min(DEFAULT_SIM_ROBOTS, largest)
    if args.sim_robots > largest:
        ap.error(f"--sim-robots {args.sim_robots}: more than the study's largest fleet (--robots up to {largest})")
    if args.sim_steps is None:
        args.sim_steps = min(DEFAULT_SIM_STEPS, args.steps)
    if args.sim_steps > args.steps:
        ap.error(f"--sim-steps {args.sim_steps}: longer than the study's runs (--steps {args.steps})")
    args.sim_schedule = args.sim_schedule or "adg"
    if args.video is not None:
        why = check_video_path(args.video, option="--video")
        if why:
            ap.error(why)
        from qlmujoco import render

        try:
            render.check_renderer()
        except render.RendererUnavailable as exc:
            ap.error(f"--video: {exc}")


def simulate_method(args, method: str, video: FilePath | None) -> dict:
    """One simulated run of ``method`` (module docstring): its record."""
    from qlmujoco.warehouse.lifelong import run_lifelong
    from qlmujoco.warehouse.planners import make_planner
    from qlmujoco.warehouse.sim import VIDEO_FPS, VIDEO_SPEEDUP, render_window_video, simulate_window

    problem = args.problem_obj
    t0 = time.perf_counter()
    result = run_lifelong(problem, make_planner(method), robots=args.sim_robots, steps=args.sim_steps,
                          seed=args.first_seed, time_limit_s=args.time_limit, action_model="grid4", record=True)
    rec = result.record()
    if not result.valid:
        return {**rec, "sim_robots": args.sim_robots, "sim_steps": args.sim_steps, "robot_contacts": None,
                "delay_steps": None, "sim_failure": "the grid plan broke a rule: not driven"}
    free = problem.free.reshape(problem.height, problem.width)
    sim = simulate_window(free, result.positions, schedule=args.sim_schedule,
                          record_dt=VIDEO_SPEEDUP / VIDEO_FPS if video else None)
    rec.update(sim_robots=args.sim_robots, sim_steps=args.sim_steps, sim_schedule=args.sim_schedule,
               robot_contacts=sim["robot_contacts"], shelf_contacts=sim["obstacle_contacts"],
               delay_steps=_none_if_nan(sim["delay_steps"]), sim_completed=sim["completed"],
               sim_success=sim["success"], sim_failure=sim["failure"],
               **{k: sim[k] for k in ("cell_size_m", "step_s", "time_s", "moves", "type2_edges", "following_cycles",
                                      "adg_wait_s", "min_robot_gap_m",
                                      "robot_contact_pairs", "warnings", "battery_energy_j")},
               delay_steps_per_robot=[_none_if_nan(d) for d in sim["delay_steps_per_robot"]],
               sim_wall_s=sim["wall_s"], plan_and_sim_wall_s=time.perf_counter() - t0)
    if video:
        t1 = time.perf_counter()
        frames = render_window_video(free, result.positions, sim, video, tasks_done=result.tasks_done,
                                     goals=result.goals, title=f"{method}, {args.sim_schedule.upper()}")
        rec.update(video=str(video), video_frames=frames, video_fps=VIDEO_FPS, video_speedup=VIDEO_SPEEDUP,
                   video_wall_s=time.perf_counter() - t1)
    return rec


def _none_if_nan(x):
    return None if x is None or math.isnan(x) else float(x)


def run_simulations(args, files) -> tuple[list[dict], str]:
    """Every method's simulated run (module docstring), written to ``OUT/sim.json``; returns the
    records and an error line ("" when all went through). A failure keeps the study's results."""
    from qlmujoco.cli import say
    from qlmujoco.report import write_json

    records, error = [], ""
    for k, method in enumerate(args.methods):
        say(f"MuJoCo window: {method}, {args.sim_robots} robots, {args.sim_steps} steps (grid4 plan, "
            f"{args.sim_schedule} schedule)")
        try:
            records.append(simulate_method(args, method, args.video if k == 0 else None))
        except Exception as exc:  # the study's own results are kept
            error = f"the MuJoCo window of {method} failed: {type(exc).__name__}: {exc}"
            say(f"error: {error}")
            break
    if records:
        files.add(write_json(args.out / "sim.json", {"sim_records": records}))
    if records and "video" in records[0]:
        say(f"wrote {records[0]['video']}: {records[0]['video_frames']} frames at {records[0]['video_fps']:g} fps, "
            f"{records[0]['video_speedup']:g} simulated s per video s, in {records[0]['video_wall_s']:.0f} s")
    return records, error


def format_sim_table(records: list[dict]) -> str:
    def f(x, d=1):
        return "-" if x is None or math.isnan(x) else f"{x:.{d}f}"

    lines = ["| method | robots | steps | schedule | tasks | moves | robot contacts | shelf contacts | min gap (m) | "
             "delay (steps) | mean robot delay | mean ADG wait (s) | simulated s | MuJoCo wall s |", "|" + " --- |" * 14]
    for r in records:
        per = [np.nan if d is None else d for d in r.get("delay_steps_per_robot") or [None]]
        lines.append(f"| {r['method']} | {r['sim_robots']} | {r['sim_steps']} | {r.get('sim_schedule', '-')} | "
                     f"{r['tasks_finished']} | {r.get('moves', '-')} | {r['robot_contacts']} | "
                     f"{r.get('shelf_contacts', '-')} | {f(r.get('min_robot_gap_m'), 3)} | {f(r['delay_steps'])} | "
                     f"{f(float(np.mean(per)))} | {f(float(np.mean(r.get('adg_wait_s') or [np.nan])))} | "
                     f"{f(r.get('time_s'))} | {f(r.get('sim_wall_s'))} |"
                     + ("" if r.get("sim_completed", True) else f"\n|  | stopped: {r['sim_failure']} |" + " |" * 12))
    return "\n".join(lines)
