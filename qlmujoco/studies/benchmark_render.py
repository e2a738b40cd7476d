"""Off-screen render speed of the lars_map1 scene at 640 x 480 (EGL; software Mesa without a GPU).

    python -m experiments.benchmark_render [--frames 60]

For each camera (``top``, ``follow``) it renders ``--frames`` frames of the robot driving across
the map with the video overlays (reference path and trail, as `qlmujoco.render` draws them) and
prints the median frames per second of the rendering alone (no video encoding).
"""

from __future__ import annotations

from . import commands
from qlmujoco.cli import OneLineParser
from qlmujoco import render  # isort: skip  (sets MUJOCO_GL=egl before mujoco is imported)

import time

import numpy as np

from qlmujoco.grid import load_map
from qlmujoco.path import Pose, path_from_actions
from qlmujoco.scene import compile_scene


def measure(camera: str, frames: int, width: int = render.WIDTH, height: int = render.HEIGHT) -> float:
    """Median frames per second rendering ``frames`` frames with ``camera``."""
    grid_map = load_map("lars_map1")
    # Down the free column 9 and back along row 15: 23 moves.
    path = path_from_actions(grid_map, Pose(0, 9, 0), [0] * 15 + [2] + [0] * 8)
    model = compile_scene(grid_map, path.start)
    waypoints = path.waypoints(grid_map)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(waypoints, axis=0).T))])
    t = s / 0.12
    yaw = np.arctan2(*np.diff(waypoints, axis=0)[:, ::-1].T)
    yaw = np.append(yaw, yaw[-1])
    qpos = render.trajectory_qpos(model, t, waypoints[:, 0], waypoints[:, 1], yaw,
                                  times=np.linspace(0.0, t[-1], frames))
    gen = render.render_frames(model, qpos, camera=camera, width=width, height=height, reference=waypoints)
    seconds = []
    start = time.perf_counter()
    for _ in gen:
        now = time.perf_counter()
        seconds.append(now - start)
        start = now
    return 1.0 / float(np.median(seconds[1:] if len(seconds) > 1 else seconds))


FLOOR_FPS = 10.0
"""Slowest acceptable software rendering, frames per second."""


def main(argv=None) -> None:
    ap = OneLineParser(prog=commands.prog("benchmark_render"), description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per camera (default 60)")
    args = ap.parse_args(argv)
    if args.frames < 2:
        ap.error(f"--frames must be at least 2, got {args.frames}")
    for camera in ("top", "follow"):
        fps = measure(camera, args.frames)
        print(f"lars_map1, camera {camera}, {render.WIDTH}x{render.HEIGHT}: median {fps:.1f} fps "
              f"over {args.frames} frames; floor {FLOOR_FPS:g} fps"
              + ("" if fps >= FLOOR_FPS else f"  << UNDER THE {FLOOR_FPS:g} fps FLOOR"))


if __name__ == "__main__":
    main()
