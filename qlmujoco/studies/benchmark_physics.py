"""Physics benchmark: one Pioneer 3-DX following a lars_map1 path in MuJoCo. Prints, asserts nothing.

The path starts at cell (0, 0) facing +x and visits the four targets in target order, each leg a
shortest 4-connected path (Dijkstra), turning in place before each move. Printed, as medians over
``--repeats`` runs, each with wall-clock and CPU time (``time.process_time``; on a shared machine
the CPU time is the fairer figure), real-time factor = simulated time / time of the whole call:

* the closed loop (`simulate`, vector-field controller, 20 Hz control, 10 ms implicitfast physics)
  three times, adding one part of the model at a time, with the cost of each in us per step:
  the contact model without tyre scrub (no scrub tendon, frictionless condim-1 caster, pyramidal
  cones) and no drive loop; + tyre scrub (the tendon) and caster friction, elliptic cones; + the
  firmware drive loop (the whole model, floor 300x). The drive-train energy is part of every run (a row copy per step, one
  vectorised evaluation at the end; its cost is printed too);
* the whole model stepped one physics step per MuJoCo call (``simulate(stepping="per_step")``,
  the stepping before the wheel sensors kept a history): its speed, and every metric of the tour
  against the default stepping's (tolerance 0.5 %);
* physics alone: the same number of ``mj_step`` calls, in chunks of one control period, with
  constant wheel commands (turning in place at the start cell), and the closed loop's speed as a
  share of it (floor 75 %);
* all of the above timed in rounds, each round running every workload once in turn, so that a
  shared machine's drifting speed reaches each alike; the share is the median of the rounds' own
  ratios;
* the controller's cost: its calls alone (the run's recorded poses replayed through a fresh
  controller) as a share of the physics time.

Figures under their floor are marked.

``--survey N`` also runs the greedy Dijkstra tour from N random start poses of lars_map1 with each
controller (and each ``--kf`` gain) and prints success and tracking error.

Run single-threaded (MuJoCo steps on the calling thread; the numpy work is tiny)::

    python -m experiments.benchmark_physics [--repeats 5] [--survey 24 --kf 5 10 20 40]
        [--timesteps 0.000625 0.0025 0.005 0.01]
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco import Pose, load_map, path_from_actions
from qlmujoco.control import K_F, VectorFieldController, WaypointController
from qlmujoco.drive import DriveLoop
from qlmujoco.energy import run_energy
from qlmujoco.scene import LEFT_ACTUATOR, RIGHT_ACTUATOR, compile_scene, set_robot_pose
from qlmujoco.planners import drive_cells
from qlmujoco.search import DIJKSTRA, shortest_path
from qlmujoco.simulate import CONTROL_HZ, simulate


def targets_in_order_path(grid_map, start: Pose):
    """The start pose, then every target in target order along shortest paths."""
    cells = [start.cell]
    for goal in grid_map.targets:
        leg = shortest_path(DIJKSTRA, grid_map.obstacles, cells[-1][0], cells[-1][1], goal[0], goal[1])
        cells += [(int(r), int(c)) for r, c in leg[1:]]
    actions, _ = drive_cells(np.asarray(cells, dtype=np.int64), start.heading)
    return path_from_actions(grid_map, start, actions, planner="dijkstra-in-order")


def physics_only(model, start_xy_yaw, steps: int, nsub: int, left: float, right: float) -> float:
    """Run ``steps`` physics steps in chunks of ``nsub``, wheel commands held constant; returns
    MuJoCo's own step timer (s per step)."""
    data = mujoco.MjData(model)
    set_robot_pose(model, data, *start_xy_yaw)
    data.ctrl[model.actuator(LEFT_ACTUATOR).id] = left
    data.ctrl[model.actuator(RIGHT_ACTUATOR).id] = right
    for _ in range(steps // nsub):
        mujoco.mj_step(model, data, nstep=nsub)
    timer = data.timer[mujoco.mjtTimer.mjTIMER_STEP]
    return timer.duration / max(timer.number, 1)


def controller_only(path, grid_map, result) -> float:
    """Wall time (s) of the controller calls of a run: its recorded poses fed to a fresh controller."""
    ctl = VectorFieldController()
    ctl.reset(path.waypoints(grid_map))
    poses = list(zip(result.x.tolist(), result.y.tolist(), result.yaw.tolist()))
    t0 = time.perf_counter()
    for x, y, yaw in poses:
        ctl(x, y, yaw)
    return time.perf_counter() - t0


CLOSED_LOOP_FLOOR = 300.0
"""The closed loop with the whole model must run at least this many times faster than real time."""
PHYSICS_SHARE_FLOOR = 0.75
"""The closed loop with the whole model must run at least this share of the speed of MuJoCo's
steps alone on the same model (issue 15), measured in the same run."""
STEPPING_TOLERANCE = 0.005
"""Every metric of the tour with one MuJoCo call per control period must be within this relative
difference of the per-step stepping's (issue 15)."""
TOUR_METRICS = ("time", "effort", "mechanical_energy", "motor_energy", "battery_energy", "tracking_rms",
                "tracking_max")


def _old_contacts(model) -> None:
    """Switch a compiled scene back to the contact model without tyre scrub: no scrub tendon, a
    frictionless condim-1 caster, pyramidal cones, impratio 1."""
    model.tendon_frictionloss[model.tendon("tyre_scrub").id] = 0.0
    caster = model.geom("caster_collision").id
    model.geom_condim[caster] = 1
    model.geom_friction[caster] = 0.0
    model.opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    model.opt.impratio = 1.0


def _interleaved(workloads: dict, repeats: int) -> dict:
    """{name: (wall times, CPU times, last result)} of ``repeats`` rounds, each round calling
    every workload once in turn. On a machine whose speed drifts (a shared host), interleaving
    puts the drift into every workload alike, so ratios taken within a round stay fair."""
    out = {name: ([], [], None) for name in workloads}
    for _ in range(repeats):
        for name, fn in workloads.items():
            w0, c0 = time.perf_counter(), time.process_time()
            result = fn()
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
            walls, cpus, _ = out[name]
            walls.append(wall)
            cpus.append(cpu)
            out[name] = (walls, cpus, result)
    return out


def _relative(a: float, b: float) -> float:
    """|a - b| / |b| (0 when both are 0)."""
    return 0.0 if a == b else abs(a - b) / max(abs(b), 1e-300)


def mark(factor: float, floor: float) -> str:
    return "" if factor >= floor else f"  << UNDER THE {floor:g}x FLOOR"


def bench(repeats: int = 5) -> None:
    grid_map = load_map("lars_map1")
    path = targets_in_order_path(grid_map, Pose(0, 0, 0))
    full = compile_scene(grid_map, start=path.start)
    old = compile_scene(grid_map, start=path.start)
    _old_contacts(old)
    x0, y0 = path.waypoints(grid_map)[0]
    variants = [
        ("no tyre scrub (no scrub tendon, frictionless caster, pyramidal cones), no drive loop", old, DriveLoop.ideal()),
        ("+ tyre scrub (tendon), caster friction, elliptic cones", full, DriveLoop.ideal()),
        ("+ firmware drive loop (ramps every step, latency): the whole model", full, DriveLoop()),
    ]
    result = simulate(grid_map, path, VectorFieldController(), model=full)  # warm-up
    nsub = int(round(result.control_dt / full.opt.timestep))
    spin = VectorFieldController().robot.wheel_speeds(0.0, 1.2)
    workloads = {name: (lambda model=model, loop=loop: simulate(grid_map, path, VectorFieldController(), model=model,
                                                                drive_loop=loop))
                 for name, model, loop in variants}
    workloads["per_step"] = lambda: simulate(grid_map, path, VectorFieldController(), model=full, stepping="per_step")
    alone = {"no tyre scrub": old, "whole model": full}
    for name, model in alone.items():
        workloads[name] = lambda model=model: physics_only(model, (x0, y0, path.start.yaw), result.steps, nsub, *spin)
    timed = _interleaved(workloads, repeats)
    print(f"physics   lars_map1, {path.forward_moves} moves from {path.start}, targets in order, vector field, "
          f"{full.opt.timestep * 1e3:g} ms steps, {1 / result.control_dt:g} Hz control; medians of {repeats} rounds, "
          "each round running every line below once in turn; wall clock and CPU time (the machine is shared: the "
          "CPU figure is the fairer one)")
    previous = None
    for name, model, loop in variants:
        walls, cpus, r = timed[name]
        wall, cpu = float(np.median(walls)), float(np.median(cpus))
        per_step = 1e6 * cpu / r.steps
        cost = "" if previous is None else f", +{per_step - previous:.1f} us/step"
        floor = CLOSED_LOOP_FLOOR if loop == DriveLoop() else 0.0
        print(f"          {name}: {r.time / wall:.0f}x real time wall, {r.time / cpu:.0f}x CPU "
              f"({per_step:.1f} us CPU per step{cost}){mark(r.time / cpu, floor) if floor else ''}")
        previous = per_step
    result, whole_cpus = r, timed[variants[-1][0]][1]
    walls, cpus, reference = timed["per_step"]
    print(f"          the whole model stepped one physics step per MuJoCo call (the former stepping): "
          f"{reference.time / np.median(walls):.0f}x real time wall, {reference.time / np.median(cpus):.0f}x CPU "
          f"({1e6 * np.median(cpus) / reference.steps:.1f} us CPU per step)")
    for name in alone:
        walls, cpus, step_timer = timed[name]
        print(f"          physics steps alone, {name} (mj_step, nstep={nsub}, turning in place): "
              f"{result.time / np.median(walls):.0f}x wall, {result.time / np.median(cpus):.0f}x CPU "
              f"({1e6 * np.median(cpus) / result.steps:.1f} us per step; MuJoCo's step timer "
              f"{1e6 * step_timer:.1f} us)")
    phys_cpus = timed["whole model"][1]
    phys = float(np.median(phys_cpus))
    rounds = [a / b for a, b in zip(phys_cpus, whole_cpus)]
    share = float(np.median(rounds))
    print(f"          the whole model's closed loop runs at {100 * share:.0f} % of the speed of its physics steps "
          f"alone (CPU; median over the rounds of each round's ratio, {100 * min(rounds):.0f} to "
          f"{100 * max(rounds):.0f} %; ratio of the medians {100 * phys / float(np.median(whole_cpus)):.0f} %); "
          f"floor {100 * PHYSICS_SHARE_FLOOR:.0f} %" + ("" if share >= PHYSICS_SHARE_FLOOR else "  << UNDER THE FLOOR"))
    worst = max(TOUR_METRICS, key=lambda k: _relative(getattr(result, k), getattr(reference, k)))
    gap = _relative(getattr(result, worst), getattr(reference, worst))
    print(f"          one MuJoCo call per control period against one per physics step: every metric of the tour "
          f"within {100 * gap:.2g} % (largest: {worst}); tolerance {100 * STEPPING_TOLERANCE:g} %"
          + ("" if gap <= STEPPING_TOLERANCE else "  << OVER THE TOLERANCE"))
    ctrl = [controller_only(path, grid_map, result) for _ in range(repeats)]
    share = 100.0 * float(np.median(ctrl)) / phys
    print(f"          controller calls: {share:.1f}% of the physics steps' time ({len(result.t)} calls, "
          f"{1e6 * np.median(ctrl) / len(result.t):.1f} us each); floor <= 30%"
          + ("" if share <= 30 else "  << OVER THE 30% CEILING"))
    t0 = time.process_time()
    for _ in range(20):
        run_energy(np.ones((result.steps, 2)), np.ones((result.steps, 2)), full.opt.timestep, result.time)
    print(f"          drive-train energy of the whole run, vectorised after it: "
          f"{1e3 * (time.process_time() - t0) / 20:.2f} ms CPU")
    print(f"          {result}")
    print(f"          tracking error rms {100 * result.tracking_rms:.2f} cm, max {100 * result.tracking_max:.2f} cm; "
          f"effort {result.effort:.1f} rad, mechanical {result.mechanical_energy:.2f} J, motor "
          f"{result.motor_energy:.2f} J, battery {result.battery_energy:.0f} J")


def timestep_study(timesteps) -> None:
    """The benchmark tour's metrics at each physics time step, with each controller."""
    grid_map = load_map("lars_map1")
    path = targets_in_order_path(grid_map, Pose(0, 0, 0))
    print("timestep  lars_map1 benchmark tour, default model and drive loop")
    for dt in timesteps:
        model = compile_scene(grid_map, start=path.start, timestep=dt)
        for name, make in (("vector field", VectorFieldController), ("waypoint", WaypointController)):
            c0 = time.process_time()
            r = simulate(grid_map, path, make(), model=model)
            cpu = time.process_time() - c0
            print(f"          {1e3 * dt:g} ms, {name:12s}: time {r.time:.2f} s, effort {r.effort:.1f} rad, mechanical "
                  f"{r.mechanical_energy:.2f} J, motor {r.motor_energy:.2f} J, battery {r.battery_energy:.0f} J, "
                  f"tracking rms {100 * r.tracking_rms:.2f} cm, max {100 * r.tracking_max:.2f} cm; "
                  f"{r.time / cpu:.0f}x real time CPU")


def random_greedy_tours(grid_map, n_starts: int, seed: int = 0) -> list:
    """Greedy Dijkstra tours (`planners.plan_greedy`) from ``n_starts`` seeded random start poses."""
    from qlmujoco.planners import plan_greedy

    rng = np.random.default_rng(seed)
    free = grid_map.free_cells
    picks = rng.choice(len(free), size=min(n_starts, len(free)), replace=False)
    return [plan_greedy(grid_map, Pose(*free[i], int(rng.integers(4)))) for i in picks]


def survey(n_starts: int, gains, seed: int = 0) -> None:
    grid_map = load_map("lars_map1")
    model = compile_scene(grid_map)
    paths = random_greedy_tours(grid_map, n_starts, seed)
    controllers = [(f"vector field k_f={k:g}", lambda k=k: VectorFieldController(k_f=k)) for k in gains]
    controllers.append(("waypoint", WaypointController))
    print(f"survey    lars_map1, greedy Dijkstra tours from {len(paths)} random start poses (seed {seed}), "
          f"control {CONTROL_HZ:g} Hz")
    for name, make in controllers:
        results = [simulate(grid_map, p, make(), model=model) for p in paths]
        ok = [r for r in results if r.success]
        rms = np.sqrt(np.mean([r.tracking_rms**2 for r in results]))
        worst = max(r.tracking_max for r in results)
        fails = sorted({r.failure for r in results if not r.success})
        print(f"          {name:24s} success {len(ok)}/{len(results)}, tracking rms {100 * rms:.2f} cm "
              f"(pooled), max {100 * worst:.2f} cm, mean time {np.mean([r.time for r in results]):.1f} s, "
              f"mean effort {np.mean([r.effort for r in results]):.0f} rad, "
              f"mean battery energy {np.mean([r.battery_energy for r in results]):.0f} J" + (f"; failures: {fails}" if fails else ""))


def run(repeats: int = 5, survey_starts: int = 0, gains=(K_F,)) -> None:
    """Print the benchmark (and, with ``survey_starts`` > 0, the tracking survey over ``gains``).
    Takes no command line, so `benchmark` can call it as it is."""
    bench(repeats)
    if survey_starts:
        survey(survey_starts, gains)


def main(argv: list[str] | None = None) -> None:
    ap = OneLineParser(prog=commands.prog("benchmark_physics"), description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs (default 5)")
    ap.add_argument("--survey", type=int, default=0, metavar="N", help="also survey N random start poses")
    ap.add_argument("--kf", type=float, nargs="+", default=[K_F], help=f"gains for the survey (default {K_F:g})")
    ap.add_argument("--timesteps", type=float, nargs="+", metavar="S",
                    help="also run the tour at these physics time steps, s (e.g. 0.000625 0.0025 0.005 0.01)")
    args = ap.parse_args(argv)
    run(args.repeats, args.survey, args.kf)
    if args.timesteps:
        timestep_study(args.timesteps)


if __name__ == "__main__":
    main()
