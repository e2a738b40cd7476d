"""How each part of the firmware drive loop changes tracking, time and energy. Prints a table.

Greedy Dijkstra tours of lars_map1 (`benchmark_physics.random_greedy_tours`, as in its survey) from
``--starts`` seeded random start poses, driven with each controller under these drive loops (`drive.DriveLoop`):

* ideal: the controller's wheel speeds go straight to the wheels (no limits, latency or noise);
* each part alone on top of the ideal loop: the acceleration limits, the 100 ms latency, the
  300 deg/s yaw cap, the motion-capture pose noise;
* default: limits, latency and yaw cap (`simulate`'s default);
* default + noise.

Columns: success rate, tracking error (axle to path; RMS pooled over runs, and the worst), mean
time, mean battery and motor energy.

Run: ``python -m experiments.drive_loop_ablation [--starts 8] [--seed 0]``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import commands
from qlmujoco.cli import OneLineParser
from .benchmark_physics import random_greedy_tours
from qlmujoco import load_map
from qlmujoco.control import VectorFieldController, WaypointController
from qlmujoco.drive import DriveLoop
from qlmujoco.scene import compile_scene
from qlmujoco.simulate import simulate


def loops(seed: int) -> dict[str, DriveLoop]:
    """The drive loops compared, by name."""
    ideal, default = DriveLoop.ideal(), DriveLoop()
    limits = dict(linear_accel=default.linear_accel, linear_decel=default.linear_decel,
                  angular_accel=default.angular_accel, angular_decel=default.angular_decel)
    return {
        "ideal": ideal,
        "acceleration limits only": replace(ideal, **limits),
        "latency only (100 ms)": replace(ideal, latency=default.latency),
        "yaw cap only (300 deg/s)": replace(ideal, max_yaw_rate=default.max_yaw_rate),
        "pose noise only": ideal.with_mocap_noise(seed),
        "default": default,
        "default + pose noise": default.with_mocap_noise(seed),
    }


def ablation(n_starts: int = 8, seed: int = 0) -> list[dict]:
    grid_map = load_map("lars_map1")
    model = compile_scene(grid_map)
    paths = random_greedy_tours(grid_map, n_starts, seed)
    rows = []
    for controller in (VectorFieldController, WaypointController):
        for name, loop in loops(seed).items():
            results = [simulate(grid_map, p, controller(), model=model, drive_loop=loop) for p in paths]
            ok = [r for r in results if r.success]
            rows.append({
                "controller": "vector field" if controller is VectorFieldController else "waypoint",
                "drive loop": name,
                "success": len(ok) / len(results),
                "rms_cm": 100 * float(np.sqrt(np.mean([r.tracking_rms**2 for r in results]))),
                "max_cm": 100 * max(r.tracking_max for r in results),
                "time_s": float(np.mean([r.time for r in ok])) if ok else float("nan"),
                "battery_j": float(np.mean([r.battery_energy for r in ok])) if ok else float("nan"),
                "motor_j": float(np.mean([r.motor_energy for r in ok])) if ok else float("nan"),
                "failures": sorted({r.failure for r in results if not r.success}),
            })
    return rows


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("drive_loop_ablation"),
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=8, help="random start poses (default 8)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the start poses and the pose noise (default 0)")
    args = ap.parse_args(argv)
    rows = ablation(args.starts, args.seed)
    print(f"lars_map1, greedy Dijkstra tours from {args.starts} random start poses (seed {args.seed}); means over "
          "successful runs")
    print("| controller | drive loop | success | tracking RMS (cm) | tracking max (cm) | time (s) | battery (J) | "
          "motor (J) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        print(f"| {r['controller']} | {r['drive loop']} | {100 * r['success']:.0f} % | {r['rms_cm']:.2f} | "
              f"{r['max_cm']:.2f} | {r['time_s']:.1f} | {r['battery_j']:.0f} | {r['motor_j']:.1f} |")
        if r["failures"]:
            print(f"|  | failures: {'; '.join(r['failures'])} | | | | | | |")


if __name__ == "__main__":
    main()
