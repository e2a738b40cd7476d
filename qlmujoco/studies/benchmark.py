"""Speed benchmark: prints medians, asserts nothing.

Sections:
* training: one ``lars2023`` Q-table on lars_map1 (50,000 episodes).
* planning: one multi-target path from each of the 524 start poses, per planner.
* physics: one Pioneer following a path with the vector-field controller (`benchmark_physics`).
* rendering: 640 x 480 frames through software EGL (`benchmark_render`).

Every figure that misses its floor is marked ``<< UNDER ... FLOOR`` / ``<< OVER ... FLOOR``. The
machine is shared: the physics section gives CPU time beside wall time.

Run: ``python -m experiments.benchmark [--section training planning physics render]``.
Compiled kernels are loaded (or compiled) before any timing starts.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from . import commands
from qlmujoco.cli import OneLineParser

AUTHORS_TRAINING_S = 150.0
"""Training time of one map-1 table in the authors' implementation, s: 150 ± 3 s (the
dissertation, section 2.2.3.1, on the authors' machine; not measured by this benchmark)."""


def over(value: float, ceiling: float, unit: str) -> str:
    """A marker for a time above its floor (the slowest acceptable), else ''."""
    return "" if value <= ceiling else f"  << OVER THE {ceiling:g} {unit} FLOOR"


def bench_training(repeats: int = 5) -> None:
    from qlmujoco import build_mdp, load_map
    from qlmujoco.qlearning import train

    mdp = build_mdp(load_map("lars_map1"), "lars2023")
    train(mdp, "lars2023", seed=0)  # warm-up: load or compile the kernels
    times = []
    for seed in range(repeats):
        t0 = time.perf_counter()
        train(mdp, "lars2023", seed=seed)
        times.append(time.perf_counter() - t0)
    med = float(np.median(times))
    print(f"training  lars2023, lars_map1, 50,000 episodes: median {med:.3f} s over {repeats} seeds "
          f"(min {min(times):.3f}, max {max(times):.3f}); floor 1 s{over(med, 1.0, 's')}")
    print(f"          vs the authors' {AUTHORS_TRAINING_S:.0f} s (dissertation section 2.2.3.1, their machine): "
          f"{AUTHORS_TRAINING_S / med:.0f}x faster")


def bench_planning(repeats: int = 21) -> None:
    from qlmujoco import build_mdp, load_map
    from qlmujoco.evaluate import all_start_poses, time_plan
    from qlmujoco.planners import DISPLAY_NAMES, planners_for
    from qlmujoco.qlearning import train

    grid_map = load_map("lars_map1")
    mdp = build_mdp(grid_map, "lars2023")
    q = train(mdp, "lars2023", seed=0).q
    starts = all_start_poses(grid_map)
    floors = {"ql": 0.02, "dijkstra": 0.2, "astar": 0.2, "bfs": 0.2, "optimal": 20.0}
    for name, plan in planners_for(mdp, q).items():
        plan(starts[0])
        per_start = [time_plan(plan, s, repeats)[1] for s in starts]
        med = float(np.median(per_start))
        print(f"planning  {DISPLAY_NAMES[name]:<8} median {med:.4f} ms, p95 "
              f"{np.percentile(per_start, 95):.4f} ms over {len(starts)} start poses "
              f"(each the median of {repeats} calls); floor {floors[name]} ms{over(med, floors[name], 'ms')}")


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("benchmark"), description=__doc__.splitlines()[0])
    ap.add_argument("--section", nargs="+", default=["training", "planning", "physics", "render"],
                    choices=["training", "planning", "physics", "render"])
    args = ap.parse_args(argv)
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}, numpy {np.__version__}")
    if "training" in args.section:
        bench_training()
    if "planning" in args.section:
        bench_planning()
    if "physics" in args.section:
        from . import benchmark_physics

        benchmark_physics.run()
    if "render" in args.section:
        from . import benchmark_render

        benchmark_render.main([])


if __name__ == "__main__":
    main()
