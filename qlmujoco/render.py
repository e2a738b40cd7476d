"""Headless videos of simulated runs: replay a trajectory in the map scene and write an MP4.

Off-screen rendering needs an OpenGL context; on a machine without a display that is EGL (on Mesa's
software rasteriser if there is no GPU). MuJoCo picks its OpenGL backend from the ``MUJOCO_GL``
environment variable once, when ``mujoco`` is first imported. Importing ``qlmujoco`` (any of its
modules) sets ``MUJOCO_GL=egl`` unless it is already set, before the package imports mujoco, so
**import qlmujoco before anything else imports mujoco** (or export ``MUJOCO_GL=egl`` yourself);
otherwise the setting comes too late and rendering fails with the message of `RendererUnavailable`.

A video replays a sequence of ``qpos`` vectors, one per frame, in the scene of `qlmujoco.scene`:
the robot, the shelves and the target discs from the model, and two overlays drawn as extra
geoms into the renderer's scene: the reference path (the waypoint polyline, blue) and the trail of
where the robot has been (orange). The top-down camera ``top`` is the default; ``follow`` rides
behind the robot.

Speed: about 40 to 50 frames/s at 640 x 480 through EGL on Mesa's software rasteriser (2 shared
cores, no GPU), overlays included; ``python -m experiments.benchmark_render`` measures it. A
2-minute run at the default 8x speed-up (488 frames) renders and encodes in about 17 s.
"""

from __future__ import annotations

import contextlib
import os

from pathlib import Path as FilePath
from typing import Iterator, Sequence

import imageio.v2 as imageio
import mujoco
import numpy as np

from . import GL_CHOSEN_TOO_LATE
from .files import atomic_output
from .grid import GridMap
from .path import Path
from .scene import LEFT_JOINT, RIGHT_JOINT, ROBOT_BODY, compile_scene

WIDTH, HEIGHT = 640, 480
"""Default frame size, pixels (ffmpeg's H.264 wants multiples of 16)."""
FPS = 30
"""Default video frame rate, frames per second of video."""
SPEEDUP = 8.0
"""Default playback speed-up: simulated seconds per video second. A 2-minute run becomes a 15 s
clip."""
TRAIL_STEP = 0.02
"""The trail keeps a point each time the robot has moved this far (m), to bound the geoms drawn."""

REFERENCE_RGBA = np.array([0.15, 0.35, 0.95, 1.0], dtype=np.float32)
TRAIL_RGBA = np.array([1.0, 0.45, 0.0, 1.0], dtype=np.float32)


class RendererUnavailable(RuntimeError):
    """No OpenGL context could be made for off-screen rendering."""


@contextlib.contextmanager
def open_renderer(model: mujoco.MjModel, width: int = WIDTH, height: int = HEIGHT) -> Iterator[mujoco.Renderer]:
    """A `mujoco.Renderer` for ``model``, closed on exit.

    Raises:
        RendererUnavailable: no OpenGL context (EGL/Mesa missing, or mujoco imported before this
            module set ``MUJOCO_GL``); the message says what to install or set.
        ValueError: the frame is larger than the model's off-screen buffer.
    """
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except ValueError:
        raise
    except Exception as exc:  # ImportError, RuntimeError, mujoco.FatalError: no GL context
        if GL_CHOSEN_TOO_LATE:
            backend = ("MUJOCO_GL was unset when mujoco was imported, before qlmujoco, so "
                       "mujoco did not choose EGL")
        else:
            backend = f"MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r}"
        raise RendererUnavailable(
            f"cannot create an off-screen OpenGL context ({backend}): {exc}. "
            "Headless rendering needs EGL with Mesa's drivers (Debian/Ubuntu: "
            "apt-get install libegl1 libgl1-mesa-dri), and MUJOCO_GL=egl set before mujoco is "
            "first imported (import qlmujoco first, or export MUJOCO_GL=egl)."
        ) from exc
    try:
        yield renderer
    finally:
        renderer.close()


def frame_times(duration: float, fps: float = FPS, speedup: float = SPEEDUP) -> np.ndarray:
    """Simulated times (s) of the video frames for a run of ``duration`` seconds: one frame every
    ``speedup / fps`` simulated seconds from 0, the last frame at ``duration``."""
    if not (fps > 0 and speedup > 0):
        raise ValueError(f"fps and speedup must be positive, got fps={fps}, speedup={speedup}")
    times = np.arange(0.0, duration, speedup / fps)
    return np.append(times, duration) if duration > 0 else np.zeros(1)


def trajectory_qpos(model: mujoco.MjModel, t, x, y, yaw, left=None, right=None, times=None) -> np.ndarray:
    """qpos, one row per frame time, for a trajectory sampled at times ``t`` (s).

    Args:
        x, y, yaw: the robot's axle centre (m) and heading (rad, unwrapped or not): the chassis
            body origin in `pioneer3dx.xml` is the axle midpoint on the ground, so these are its
            free-joint position directly.
        left, right: measured wheel speeds (rad/s); integrated to spin the wheels. None: the
            wheels do not turn.
        times: frame times (s); None: the samples ``t`` themselves.

    Returns:
        float64 (len(times), model.nq); joints other than the robot's stay at ``model.qpos0``.
    """
    t = np.asarray(t, dtype=np.float64)
    times = t if times is None else np.asarray(times, dtype=np.float64)
    qpos = np.tile(model.qpos0, (len(times), 1))
    body = model.body(ROBOT_BODY).id
    adr = model.jnt_qposadr[model.body_jntadr[body]]
    heading = np.interp(times, t, np.unwrap(np.asarray(yaw, dtype=np.float64)))
    qpos[:, adr] = np.interp(times, t, x)
    qpos[:, adr + 1] = np.interp(times, t, y)
    qpos[:, adr + 3] = np.cos(heading / 2)
    qpos[:, adr + 4 : adr + 6] = 0.0
    qpos[:, adr + 6] = np.sin(heading / 2)
    for joint, speed in ((LEFT_JOINT, left), (RIGHT_JOINT, right)):
        if speed is None:
            continue
        speed = np.asarray(speed, dtype=np.float64)
        angle = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
        qpos[:, model.jnt_qposadr[model.joint(joint).id]] = np.interp(times, t, angle)
    return qpos


def _add_polyline(scene: mujoco.MjvScene, points: np.ndarray, z: float, width_px: float, rgba: np.ndarray) -> None:
    """Append line segments joining consecutive (x, y) ``points`` (m) at height ``z`` to ``scene``.

    Lines (``mjGEOM_LINE``, width in pixels) rather than capsules: with Mesa's software rasteriser
    400 capsules cut the frame rate from ~40 to ~2 fps, 400 lines to ~27 fps.
    """
    for a, b in zip(points[:-1], points[1:]):
        if scene.ngeom >= scene.maxgeom:
            return
        if a[0] == b[0] and a[1] == b[1]:
            continue
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_LINE, width_px,
                             np.array([a[0], a[1], z]), np.array([b[0], b[1], z]))
        scene.ngeom += 1


def render_frames(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    *,
    camera: str = "top",
    width: int = WIDTH,
    height: int = HEIGHT,
    reference: np.ndarray | None = None,
    trail: bool = True,
) -> Iterator[np.ndarray]:
    """Render one RGB frame (uint8, height x width x 3) per row of ``qpos``.

    Args:
        camera: a camera name of the model (``top`` or ``follow`` in the map scenes).
        reference: (m, 2) waypoints in metres, drawn as a polyline; None draws none.
        trail: draw the path the robot body has followed up to each frame.
    """
    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos rows have {qpos.shape[1]} entries, the model has nq = {model.nq}")
    cam = model.camera(camera).id  # KeyError names the camera
    body = model.body(ROBOT_BODY).id
    adr = model.jnt_qposadr[model.body_jntadr[body]]
    reference = None if reference is None else np.asarray(reference, dtype=np.float64).reshape(-1, 2)
    data = mujoco.MjData(model)
    line = max(1.0, height / 120)  # 4 px at 480 lines
    kept: list[np.ndarray] = []
    with open_renderer(model, width, height) as renderer:
        for row in qpos:
            data.qpos[:] = row
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            scene = renderer.scene
            if reference is not None:
                _add_polyline(scene, reference, 0.01, 0.75 * line, REFERENCE_RGBA)
            if trail:
                here = row[adr : adr + 2].copy()
                if not kept or np.hypot(*(here - kept[-1])) >= TRAIL_STEP:
                    kept.append(here)
                _add_polyline(scene, np.array(kept + [here]), 0.03, line, TRAIL_RGBA)
            yield renderer.render()


def write_video(frames: Sequence[np.ndarray] | Iterator[np.ndarray], path: str | os.PathLike, fps: float = FPS) -> FilePath:
    """Write RGB frames to an MP4 (H.264) at ``path`` through a temporary file and a rename.

    Frame sizes must be multiples of 16 (H.264 macro blocks; imageio would otherwise resize them).
    """
    path = FilePath(path)
    with atomic_output(path) as tmp:
        writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    macro_block_size=16, ffmpeg_log_level="error")
        try:
            n = 0
            for frame in frames:
                if n == 0 and (frame.shape[0] % 16 or frame.shape[1] % 16):
                    raise ValueError(f"frame size {frame.shape[1]} x {frame.shape[0]}: width and height "
                                     "must be multiples of 16")
                writer.append_data(frame)
                n += 1
        finally:
            writer.close()
        if n == 0:
            raise ValueError("no frames to write")
    return path


def render_video(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    path: str | os.PathLike,
    *,
    fps: float = FPS,
    camera: str = "top",
    width: int = WIDTH,
    height: int = HEIGHT,
    reference: np.ndarray | None = None,
    trail: bool = True,
) -> FilePath:
    """Render ``qpos`` (one row per frame) with `render_frames` and write it with `write_video`."""
    frames = render_frames(model, qpos, camera=camera, width=width, height=height, reference=reference, trail=trail)
    return write_video(frames, path, fps=fps)


def render_run(
    grid_map: GridMap,
    path: Path,
    result,
    out: str | os.PathLike,
    *,
    camera: str = "top",
    fps: float = FPS,
    speedup: float = SPEEDUP,
    width: int = WIDTH,
    height: int = HEIGHT,
    model: mujoco.MjModel | None = None,
) -> FilePath:
    """Video of a simulated run: ``result`` is a `simulate.SimResult` (or anything with arrays
    ``t, x, y, yaw, left, right``) of ``path`` on ``grid_map``; the reference is the path's
    waypoint polyline. ``speedup`` simulated seconds pass per video second. ``model``: the scene
    the run used, if not the default ``compile_scene(grid_map, path.start)``."""
    model = compile_scene(grid_map, path.start) if model is None else model
    times = frame_times(float(result.t[-1]), fps, speedup)
    qpos = trajectory_qpos(model, result.t, result.x, result.y, result.yaw, result.left, result.right, times)
    return render_video(model, qpos, out, fps=fps, camera=camera, width=width, height=height,
                        reference=path.waypoints(grid_map))
