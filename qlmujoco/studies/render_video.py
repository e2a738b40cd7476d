"""Plan a path, drive it in MuJoCo and render the run to an MP4 (headless, EGL).

    python -m experiments.render_video --map lars_map1 --planner ql --start 0 0 0 --out results/video.mp4

The ``ql`` planner needs a trained Q-table: the first run trains one (the dissertation's lars2023
schedule and rewards, ``--seed``, default 0) and caches it as
``results/render_video/<map>_ql_seed<seed>.npz``; later runs load it, and a cache file that
cannot be used is retrained and replaced (the command says so). Other planners: ``dijkstra``,
``astar``, ``bfs``, ``optimal`` (`qlmujoco.planners`). ``--moves 8`` plans with diagonal moves
(`qlmujoco.diagonal`; ``--diagonal-penalty W`` the near-obstacle term), the start heading still
given as 0..3; its Q-table is cached under its own name.

The video shows the top-down camera by default, the map as in its file (rows down the image);
``--camera follow`` is a chase camera behind the robot (`qlmujoco.render`). Numbered target
markers turn from green to grey once reached; a caption gives the planner, the simulated time
and the targets reached. ``--speedup`` simulated seconds pass per video second (default 8: a
2-minute run becomes a 15 s clip), at 30 fps; 480 x 640 (portrait) for the top camera on a map
with more rows than columns, else 640 x 480.

``--still T`` writes, instead of the video, its frame at T s of simulated time (``end``: the last
frame) as a PNG, with the trail, markers and caption the video shows then; only that frame is
rendered. ``--width`` and ``--height`` set the frame size (multiples of 16 for a video).

Before any work it checks ``--out`` (a writable path ending in ``.mp4``, or ``.png`` with
``--still``; not a folder) and that an off-screen OpenGL context can be made. Ctrl-C exits with
status 130; the video is written only when complete. The last line gives the total run time.
"""

from __future__ import annotations

import argparse
import sys
import time

# qlmujoco sets MUJOCO_GL=egl before anything imports mujoco; a backend mujoco cannot load (an
# unknown MUJOCO_GL, osmesa without its library) fails right here, with the reason.
try:
    from qlmujoco import render  # isort: skip
except RuntimeError as exc:  # render.RendererUnavailable
    raise SystemExit(f"error: {exc}") from None
import zipfile
from pathlib import Path as FilePath

from tqdm import tqdm

from . import commands
from .common import OneLineParser, add_moves_options, check_moves_options, check_video_path, study_weights
from qlmujoco.batch import CONTROLLERS
from qlmujoco.cli import OneLineParser, interruptible, phase, say, warm_up_kernels
from qlmujoco.grid import GridMap, load_map
from qlmujoco.mdp import MDP, build_mdp, check_mdp_size
from qlmujoco.path import Pose
from qlmujoco.planners import DISPLAY_NAMES, PLANNER_NAMES, planners_for
from qlmujoco.qlearning import QLearningConfig, load_table, save_table, train
from qlmujoco.simulate import simulate

CACHE_DIR = FilePath("results") / "render_video"
BAD_TABLE_ERRORS = (ValueError, OSError, EOFError, KeyError, zipfile.BadZipFile)
"""What loading a cached table may raise for a file that cannot be used (`load_table` raises
ValueError subclasses for bad and mismatched files; the rest cover older versions)."""


def q_table(mdp: MDP, seed: int, cache_dir: FilePath = CACHE_DIR):
    """The Q-table for ``mdp`` trained with ``seed`` (lars2023 schedule), from the cache if there
    and usable; otherwise trained (announced, with a progress bar) and cached."""
    path = cache_dir / table_name(mdp, seed)
    if path.exists():
        try:
            q = load_table(path, mdp).q
            say(f"loaded the Q-table from {path}")
            return q
        except BAD_TABLE_ERRORS as exc:
            say(f"retraining: the cached table {path} cannot be used ({type(exc).__name__}: {exc})")
    config = QLearningConfig.preset("lars2023")
    with tqdm(total=config.episodes, desc=f"training the Q-table (seed {seed})", unit="ep", unit_scale=True,
              file=sys.stderr) as bar:
        result = train(mdp, config, seed=seed, progress=lambda n: bar.update(n - bar.n))
    save_table(result, path)
    say(f"cached the Q-table as {path}")
    return result.q


def table_name(mdp: MDP, seed: int) -> str:
    """The cache file name of ``mdp``'s Q-table: the 8-move model's names its moves and penalty."""
    model = "" if mdp.moves == 4 else f"_m8_w{-mdp.weights.diagonal:g}"
    return f"{mdp.grid_map.name}{model}_ql_seed{seed}.npz"


def parse_args(argv=None) -> argparse.Namespace:
    ap = OneLineParser(prog=commands.prog("render_video"), description=__doc__.splitlines()[0])
    ap.add_argument("--map", default="lars_map1", help="map file or shipped map name (default lars_map1)")
    ap.add_argument("--planner", choices=PLANNER_NAMES, default="ql", help="planner (default ql)")
    ap.add_argument("--start", nargs=3, type=int, default=[0, 0, 0], metavar=("ROW", "COL", "HEADING"),
                    help="start pose (default 0 0 0)")
    ap.add_argument("--out", type=FilePath, default=None,
                    help="output MP4 (default results/video.mp4), or PNG with --still (default results/still.png)")
    ap.add_argument("--camera", choices=["top", "follow"], default="top",
                    help="top-down (default) or the chase camera")
    ap.add_argument("--speedup", type=float, default=render.SPEEDUP,
                    help=f"simulated seconds per video second (default {render.SPEEDUP:g})")
    ap.add_argument("--fps", type=float, default=render.FPS, help=f"video frame rate (default {render.FPS})")
    ap.add_argument("--controller", choices=sorted(CONTROLLERS), default="vector_field",
                    help="path follower (default vector_field)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the ql planner's Q-table (default 0)")
    ap.add_argument("--still", metavar="T", help="write only the frame at T s of simulated time ('end': the last) as a PNG")
    ap.add_argument("--width", type=int, help="frame width, pixels (default 640, or 480 for a portrait top view)")
    ap.add_argument("--height", type=int, help="frame height, pixels (default 480, or 640 for a portrait top view)")
    add_moves_options(ap)
    args = ap.parse_args(argv)
    check_moves_options(ap, args)
    if args.still is not None and args.still != "end":
        try:
            args.still = float(args.still)
        except ValueError:
            ap.error(f"--still must be a time in seconds or 'end', got {args.still!r}")
        if not args.still >= 0:
            ap.error(f"--still must be a non-negative time, got {args.still}")
    if args.out is None:
        args.out = FilePath("results/still.png" if args.still is not None else "results/video.mp4")
    for name in ("width", "height"):
        value = getattr(args, name)
        if value is not None and (value < 16 or (args.still is None and value % 16)):
            ap.error(f"--{name} must be at least 16" + ("" if args.still is not None else " and a multiple of 16 for a video")
                     + f", got {value}")
    if not args.speedup > 0:
        ap.error(f"--speedup must be positive, got {args.speedup}")
    if not args.fps > 0:
        ap.error(f"--fps must be positive, got {args.fps}")
    if args.seed < 0:
        ap.error(f"--seed must be non-negative, got {args.seed}")
    return args


def check_inputs(args) -> tuple[GridMap, Pose] | str:
    """The map and start pose, or the message of the first thing wrong with the arguments or the
    machine (the output path, the OpenGL backend), all found before any work."""
    try:
        grid_map = load_map(args.map)
        check_mdp_size(grid_map)
    except ValueError as exc:  # MapError, or over the memory budget
        return f"--map: {exc}"
    start = Pose(*args.start)
    if not grid_map.is_free(start.cell) or start.heading not in range(4):
        return f"--start: {tuple(args.start)} is not a free cell with heading 0..3 on {grid_map.name}"
    if args.moves == 8:  # the same physical heading in 45-degree units
        start = Pose(start.row, start.col, 2 * start.heading, 8)
    problem = check_video_path(args.out, ".mp4" if args.still is None else ".png")
    if problem:
        return problem
    try:
        render.check_renderer()
    except render.RendererUnavailable as exc:
        return str(exc)
    return grid_map, start


def main(argv=None) -> int:
    started = time.perf_counter()
    args = parse_args(argv)
    checked = check_inputs(args)
    if isinstance(checked, str):
        print(f"error: {checked}", file=sys.stderr)
        return 2
    grid_map, start = checked
    def kept() -> str:
        cache = CACHE_DIR / (f"{grid_map.name}_ql_seed{args.seed}.npz" if args.moves == 4 else
                             f"{grid_map.name}_m8_w{args.diagonal_penalty:g}_ql_seed{args.seed}.npz")
        return (f"nothing written to {args.out} (the video is written only when complete)"
                + (f"; the Q-table cache {cache} is kept" if args.planner == "ql" and cache.exists() else ""))

    with interruptible(kept):
        warm_up_kernels()
        mdp = build_mdp(grid_map, study_weights("lars2023", args), moves=args.moves)
        q = q_table(mdp, args.seed) if args.planner == "ql" else None
        path = planners_for(mdp, q)[args.planner](start)
        print(path)
        caption = DISPLAY_NAMES[args.planner] + ("" if args.moves == 4 else f", 8 moves, W {args.diagonal_penalty:g}")
        if not path.success:
            say(f"warning: the planned path failed ({path.failure}); rendering it anyway")
        with phase(f"simulating the run in MuJoCo ({args.controller} controller)"):
            result = simulate(grid_map, path, CONTROLLERS[args.controller]())
        print(result)
        if args.still is not None:
            with phase(f"rendering the frame at {args.still} ({args.camera} camera)"):
                out, at = render.render_still(grid_map, path, result, args.out, camera=args.camera,
                                              at=None if args.still == "end" else args.still, width=args.width,
                                              height=args.height, caption=caption)
            print(f"wrote {out}: the frame at t = {at:.1f} s of {result.time:.1f} s simulated")
        else:
            n = len(render.frame_times(float(result.t[-1]), args.fps, args.speedup))
            with tqdm(total=n, desc=f"rendering and encoding {n} frames ({args.camera} camera)", unit="frame",
                      file=sys.stderr) as bar:
                out = render.render_run(grid_map, path, result, args.out, camera=args.camera, fps=args.fps,
                                        speedup=args.speedup, width=args.width, height=args.height,
                                        caption=caption, progress=bar.update)
                seconds = bar.format_dict["elapsed"]
            print(f"wrote {out}: {n} frames, {n / args.fps:.1f} s of video for {result.time:.1f} s simulated "
                  f"({seconds:.1f} s to render)")
    print(f"\nTotal run time {time.perf_counter() - started:.0f} s (planning, simulating, rendering and encoding).")
    return 0


if __name__ == "__main__":
    sys.exit(main())
