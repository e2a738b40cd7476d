"""Plan a path, drive it in MuJoCo and render the run to an MP4 (headless, EGL).

    python -m experiments.render_video --map lars_map1 --planner ql --start 0 0 0 --out results/video.mp4

The ``ql`` planner needs a trained Q-table: the first run trains one (the dissertation's lars2023
schedule and rewards, ``--seed``, default 0) and caches it as
``results/render_video/<map>_ql_seed<seed>.npz``; later runs load it. Other planners: ``dijkstra``,
``astar``, ``bfs``, ``optimal`` (`qlmujoco.planners`). The video shows the top-down camera by
default (``--camera follow`` rides behind the robot), at ``--speedup`` simulated seconds per video
second (default 8: a 2-minute run becomes a 15 s clip), 640 x 480, 30 fps.
"""

from __future__ import annotations

# qlmujoco.render sets MUJOCO_GL=egl; it must be imported before anything imports mujoco.
from qlmujoco import render  # isort: skip

import argparse
import sys
import time
from pathlib import Path as FilePath

from qlmujoco.batch import CONTROLLERS
from qlmujoco.grid import MapError, load_map
from qlmujoco.mdp import MDP, build_mdp
from qlmujoco.path import Pose
from qlmujoco.planners import PLANNER_NAMES, planners_for
from qlmujoco.qlearning import TableMismatchError, load_table, save_table, train
from qlmujoco.simulate import simulate

CACHE_DIR = FilePath("results") / "render_video"


def q_table(mdp: MDP, seed: int, cache_dir: FilePath = CACHE_DIR):
    """The Q-table for ``mdp`` trained with ``seed`` (lars2023 schedule), from the cache if there."""
    path = cache_dir / f"{mdp.grid_map.name}_ql_seed{seed}.npz"
    if path.exists():
        try:
            return load_table(path, mdp).q
        except TableMismatchError as exc:
            print(f"retraining: cached table {path} does not fit ({exc})", file=sys.stderr)
    result = train(mdp, "lars2023", seed=seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_table(result, path)
    return result.q


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m experiments.render_video", description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="lars_map1", help="map file or shipped map name (default lars_map1)")
    ap.add_argument("--planner", choices=PLANNER_NAMES, default="ql", help="planner (default ql)")
    ap.add_argument("--start", nargs=3, type=int, default=[0, 0, 0], metavar=("ROW", "COL", "HEADING"),
                    help="start pose (default 0 0 0)")
    ap.add_argument("--out", default="results/video.mp4", help="output MP4 (default results/video.mp4)")
    ap.add_argument("--camera", choices=["top", "follow"], default="top", help="camera (default top)")
    ap.add_argument("--speedup", type=float, default=render.SPEEDUP,
                    help=f"simulated seconds per video second (default {render.SPEEDUP:g})")
    ap.add_argument("--fps", type=float, default=render.FPS, help=f"video frame rate (default {render.FPS})")
    ap.add_argument("--controller", choices=sorted(CONTROLLERS), default="vector_field",
                    help="path follower (default vector_field)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the ql planner's Q-table (default 0)")
    args = ap.parse_args(argv)
    if not args.speedup > 0:
        ap.error(f"--speedup must be positive, got {args.speedup}")
    if not args.fps > 0:
        ap.error(f"--fps must be positive, got {args.fps}")
    if args.seed < 0:
        ap.error(f"--seed must be non-negative, got {args.seed}")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        grid_map = load_map(args.map)
    except MapError as exc:
        print(f"error: --map: {exc}", file=sys.stderr)
        return 2
    start = Pose(*args.start)
    if not grid_map.is_free(start.cell) or start.heading not in range(4):
        print(f"error: --start: {start} is not a free cell with heading 0..3 on {grid_map.name}", file=sys.stderr)
        return 2
    mdp = build_mdp(grid_map, "lars2023")
    q = q_table(mdp, args.seed) if args.planner == "ql" else None
    path = planners_for(mdp, q)[args.planner](start)
    print(path)
    if not path.success:
        print(f"warning: the planned path failed ({path.failure}); rendering it anyway", file=sys.stderr)
    result = simulate(grid_map, path, CONTROLLERS[args.controller]())
    print(result)
    t0 = time.perf_counter()
    out = render.render_run(grid_map, path, result, args.out, camera=args.camera, fps=args.fps, speedup=args.speedup)
    n = len(render.frame_times(float(result.t[-1]), args.fps, args.speedup))
    print(f"wrote {out}: {n} frames, {n / args.fps:.1f} s of video for {result.time:.1f} s simulated "
          f"({time.perf_counter() - t0:.1f} s to render)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
