"""Headless videos of simulated runs: replay a trajectory in the map scene and write an MP4.

Off-screen rendering needs an OpenGL context; on a machine without a display that is EGL (on Mesa's
software rasteriser if there is no GPU). MuJoCo picks its OpenGL backend from the ``MUJOCO_GL``
environment variable once, when ``mujoco`` is first imported. Importing ``qlmujoco`` (any of its
modules) sets ``MUJOCO_GL=egl`` unless it is already set (or the system has no libEGL, see
``qlmujoco.EGL_FOUND``), before the package imports mujoco, so
**import qlmujoco before anything else imports mujoco** (or export ``MUJOCO_GL=egl`` yourself);
otherwise the setting comes too late and rendering fails with the message of `RendererUnavailable`.

A video replays a sequence of ``qpos`` vectors, one per frame, in the scene of `qlmujoco.scene`:
the robot, the shelves and the target discs from the model, and overlays: the reference path
(the waypoint polyline, blue) and the trail of where the robot has been (orange), drawn as extra
geoms into the renderer's scene; each target marker turns from green to grey once the robot has
entered its cell; the target numbers and a caption (planner, simulated time, targets reached)
are drawn onto the image.

Cameras. ``top`` (the scene's fixed camera) looks straight down with the map as in its text file:
rows run down the image, columns to the right, like ``paths.png``. ``follow`` is a chase camera:
a free camera `CHASE_DISTANCE` behind the robot along its *smoothed* heading (`smooth_heading`,
time constant `CHASE_TAU`, so a turn in place swings the view round instead of jerking it) and
pitched `CHASE_ELEVATION` degrees down, always looking at the robot. The pitch is steep enough to
see over every shelf *to the robot's mid-chassis*: a free cell centre is at least 0.33 m from a
shelf or wall face (see `qlmujoco.scene`), and a sight line falling at 55 degrees rises 0.15 +
0.33 tan 55 = 0.62 m above the floor over that distance, higher than the 0.5 m shelves. The
robot's lower body, though, reaches to within 0.06 m of a wall behind it (its tail is 0.27 m
behind the axle): at 55 degrees a wall or shelf right behind the robot hides its rear half, as
the border wall did at the start of a run from a corner. So the camera rises when it must
(`chase_elevations`): for each frame the shallowest pitch from 55 to 85 degrees at which sight
lines to points round the robot's body (`CHASE_SIGHT_POINTS`) reach the robot unobstructed (MuJoCo
ray casts, `mj_ray`), then the pitch is the lowest curve above those that changes by at most
`CHASE_PITCH_RATE` degrees per simulated second, so the camera rises ahead of an obstruction and
settles back after it.

Target numbers are drawn on a target's marker only where they can be read: not where the marker
is hidden from the camera (behind a shelf, under the robot; a ray cast from the camera), not over
the robot's image and not under the caption band.

Speed: ``python -m experiments.benchmark_render`` measures the frame rate at 640 x 480 through EGL
on Mesa's software rasteriser (path and trail overlays included; the caption and target numbers,
drawn with Pillow, cost 3 to 20 % more, measured on the loaded shared machine). docs/robot_model.md
("Videos") gives the time of a whole video.
"""

from __future__ import annotations

import contextlib
import functools
import os
import warnings

from pathlib import Path as FilePath
from typing import Iterator, Sequence

import imageio.v2 as imageio
import numpy as np

from . import EGL_FOUND, GL_CHOSEN_TOO_LATE
from .files import atomic_output
from .grid import GridMap
from .path import Path


class RendererUnavailable(RuntimeError):
    """No OpenGL context could be made for off-screen rendering."""


def _why_no_gl() -> str:
    """What is wrong with the OpenGL backend setting, as far as can be told without trying."""
    backend = os.environ.get("MUJOCO_GL", "")
    if not EGL_FOUND and backend.lower() in ("", "egl"):
        return ("this system has no EGL library, which headless rendering needs (Debian/Ubuntu: apt-get install "
                "libegl1 libgl1-mesa-dri libegl-mesa0)")
    if GL_CHOSEN_TOO_LATE:
        return ("MUJOCO_GL was unset when mujoco was imported, before qlmujoco, so mujoco did not choose "
                "EGL: import qlmujoco first, or export MUJOCO_GL=egl")
    if backend.lower() not in ("egl", "osmesa", "glfw", "glx", "cgl", "wgl"):
        return f"MUJOCO_GL={backend!r} is not a backend MuJoCo knows: set MUJOCO_GL=egl for headless rendering"
    if backend.lower() in ("glfw", "glx") and not os.environ.get("DISPLAY"):
        return f"MUJOCO_GL={backend} needs a display and DISPLAY is unset: set MUJOCO_GL=egl for headless rendering"
    if backend.lower() == "osmesa":
        return ("MUJOCO_GL=osmesa needs the OSMesa library (Debian/Ubuntu: apt-get install libosmesa6); "
                "or set MUJOCO_GL=egl")
    return (f"MUJOCO_GL={backend}: headless rendering needs EGL with Mesa's drivers (Debian/Ubuntu: "
            "apt-get install libegl1 libgl1-mesa-dri libegl-mesa0)")


try:
    import mujoco
except Exception as exc:  # MUJOCO_GL unknown, or its backend's library missing: mujoco fails on import
    raise RendererUnavailable(f"cannot import mujoco for rendering: {_why_no_gl()} "
                              f"({type(exc).__name__}: {exc})") from exc

from .scene import LEFT_JOINT, RIGHT_JOINT, ROBOT_BODY, compile_scene, robot_geom_ids  # noqa: E402  (imports mujoco)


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
TARGET_RGBA = np.array([0.10, 0.75, 0.25, 1.0], dtype=np.float32)
"""A target not yet reached (green, as the dissertation's Figure 8 draws targets)."""
VISITED_RGBA = np.array([0.45, 0.45, 0.48, 1.0], dtype=np.float32)
"""A target the robot has reached."""

CHASE_DISTANCE = 2.4
"""Chase camera: distance from the look-at point to the camera, m."""
CHASE_ELEVATION = -55.0
"""Chase camera: pitch, degrees (negative looks down). See the module docstring for the sight line."""
CHASE_LOOKAT_HEIGHT = 0.15
"""Chase camera: height of the point it looks at above the robot's axle centre, m (mid-chassis)."""
CHASE_TAU = 0.8
"""Chase camera: time constant of the heading filter, s of simulated time. A 90-degree turn in
place takes about 1.3 s; the camera follows it with this lag."""
CHASE_MAX_ELEVATION = -85.0
"""Chase camera: the steepest pitch it rises to when a shelf or wall is in the way, degrees."""
CHASE_PITCH_RATE = 30.0
"""Chase camera: the fastest its pitch changes, degrees per second of simulated time (55 to 85
degrees in 1 s)."""
CHASE_SIGHT_POINTS = np.array([
    [-0.24, 0.0, 0.10], [0.15, 0.0, 0.10], [-0.045, 0.17, 0.10], [-0.045, -0.17, 0.10], [-0.045, 0.0, 0.24],
])
"""Points on the robot the chase camera keeps in sight, in the chassis frame (m; x forward from
the axle midpoint, z up from the ground): inside the tail, nose and sides at 0.10 m (the body
runs from 0.06 to 0.237 m, nose at +0.18 m, tail at -0.27 m; `models/pioneer3dx/README.md`)
and the top plate."""
VISIBLE_GROUPS = np.array([1, 1, 1, 0, 0, 0], dtype=np.uint8)
"""Geom groups the renderer draws (MuJoCo's default: 0, 1, 2); the robot's collision geoms are in
group 3 and hide nothing."""
LABEL_STROKE = 2
"""Outline of the target numbers, pixels (black round white digits)."""
ROBOT_BOX = np.array([[x, y, z] for x in (-0.2725, 0.1825) for y in (-0.19, 0.19) for z in (0.0, 0.30)])
"""Corners of a box round the Pioneer in its chassis frame, m: the extent target numbers keep
clear of in the image."""


@contextlib.contextmanager
def open_renderer(model: mujoco.MjModel, width: int = WIDTH, height: int = HEIGHT) -> Iterator[mujoco.Renderer]:
    """A `mujoco.Renderer` for ``model``, closed on exit.

    Raises:
        RendererUnavailable: no OpenGL context (EGL/Mesa missing, a backend that needs a display,
            an unknown ``MUJOCO_GL``, or mujoco imported before this module set ``MUJOCO_GL``);
            the message says what to install or set.
        ValueError: the frame is larger than the model's off-screen buffer.
    """
    try:
        renderer = mujoco.Renderer(model, height=height, width=width)
    except ValueError:
        raise
    except Exception as exc:  # ImportError, RuntimeError, AttributeError, mujoco.FatalError: no GL context
        raise RendererUnavailable(
            f"cannot create an off-screen OpenGL context: {_why_no_gl()} "
            f"({type(exc).__name__}: {str(exc).strip() or 'no message'})"
        ) from exc
    try:
        yield renderer
    finally:
        renderer.close()


def check_renderer() -> None:
    """Open and close a tiny off-screen renderer, so that a missing OpenGL backend is found
    before any work. Raises `RendererUnavailable` (see `open_renderer`)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # glfw warns before it fails; the error says it all
        with open_renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 16, 16):
            pass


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


def smooth_heading(times, yaw, tau: float = CHASE_TAU) -> np.ndarray:
    """First-order low-pass of the heading ``yaw`` (rad) sampled at ``times`` (s): the chase
    camera's azimuth (rad, unwrapped).

    Exact for a heading held between samples: ``h[k] = h[k-1] + (1 - exp(-dt / tau)) (yaw[k] - h[k-1])``
    on the unwrapped heading, starting at ``h[0] = yaw[0]``. A step of the heading by ``a`` is
    followed as ``a (1 - exp(-t / tau))``.
    """
    times = np.asarray(times, dtype=np.float64)
    yaw = np.unwrap(np.asarray(yaw, dtype=np.float64))
    if not tau > 0:
        raise ValueError(f"tau must be positive, got {tau}")
    out = np.empty_like(yaw)
    if len(yaw) == 0:
        return out
    out[0] = yaw[0]
    gain = 1.0 - np.exp(-np.diff(times) / tau)
    for k in range(1, len(yaw)):
        out[k] = out[k - 1] + gain[k - 1] * (yaw[k] - out[k - 1])
    return out


def chase_camera(x: float, y: float, azimuth: float, elevation: float = CHASE_ELEVATION) -> mujoco.MjvCamera:
    """The free camera `CHASE_DISTANCE` behind (x, y) (m) along ``azimuth`` (rad), looking at the
    robot from ``elevation`` degrees (negative: down; default `CHASE_ELEVATION`)."""
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [x, y, CHASE_LOOKAT_HEIGHT]
    cam.distance = CHASE_DISTANCE
    cam.azimuth = float(np.degrees(azimuth))
    cam.elevation = float(elevation)
    return cam


def chase_camera_position(x: float, y: float, azimuth: float, elevation: float) -> np.ndarray:
    """Where `chase_camera` puts the eye (m): `CHASE_DISTANCE` from the look-at point, back along
    the view direction (cos e cos a, cos e sin a, sin e) of azimuth ``a`` (rad) and elevation
    ``e`` (degrees), as MuJoCo places a free camera."""
    e = np.radians(elevation)
    forward = np.array([np.cos(e) * np.cos(azimuth), np.cos(e) * np.sin(azimuth), np.sin(e)])
    return np.array([x, y, CHASE_LOOKAT_HEIGHT]) - CHASE_DISTANCE * forward


def sight_is_clear(model: mujoco.MjModel, data: mujoco.MjData, eye, point, allowed: np.ndarray) -> bool:
    """True when the first visible geom on the segment from ``eye`` to ``point`` (m) is one of
    ``allowed`` (geom ids), or there is none before ``point``."""
    eye, point = np.asarray(eye, dtype=np.float64), np.asarray(point, dtype=np.float64)
    span = point - eye
    length = float(np.linalg.norm(span))
    hit = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(model, data, eye, span / length, VISIBLE_GROUPS, 1, -1, hit)
    return dist < 0 or dist >= length - 1e-6 or int(hit[0]) in allowed


def chase_elevations(model: mujoco.MjModel, qpos: np.ndarray, times: np.ndarray, azimuth: np.ndarray,
                     rate: float = CHASE_PITCH_RATE) -> np.ndarray:
    """The chase camera's elevation (degrees, negative) in each frame: see the module docstring.

    For frame k the required pitch is the shallowest of 55, 60, ..., 85 degrees from which every
    `CHASE_SIGHT_POINTS` point of the robot is in sight (`sight_is_clear`; 85 if none is). The
    pitch used is the least curve at or above the required ones whose slope is at most ``rate``
    degrees per second: a forward pass ``p[k] = max(need[k], p[k-1] - rate dt)`` and a backward
    pass ``p[k] = max(p[k], p[k+1] - rate dt)``.
    """
    qpos = np.atleast_2d(qpos)
    times = np.asarray(times, dtype=np.float64)
    robot = robot_geom_ids(model)
    body = model.body(ROBOT_BODY).id
    data = mujoco.MjData(model)
    steps = np.arange(-CHASE_ELEVATION, -CHASE_MAX_ELEVATION + 1e-9, 5.0)
    need = np.empty(len(qpos))
    for k, row in enumerate(qpos):
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        x, y = data.xpos[body][:2]
        points = data.xpos[body] + CHASE_SIGHT_POINTS @ data.xmat[body].reshape(3, 3).T
        need[k] = steps[-1]
        for pitch in steps:
            eye = chase_camera_position(x, y, azimuth[k], -pitch)
            if all(sight_is_clear(model, data, eye, p, robot) for p in points):
                need[k] = pitch
                break
    pitch = need.copy()
    drop = rate * np.diff(times)
    for k in range(1, len(pitch)):
        pitch[k] = max(pitch[k], pitch[k - 1] - drop[k - 1])
    for k in range(len(pitch) - 2, -1, -1):
        pitch[k] = max(pitch[k], pitch[k + 1] - drop[k])
    return -pitch


def project(scene: mujoco.MjvScene, points, width: int, height: int) -> np.ndarray:
    """Pixel coordinates (column, row; float) of world ``points`` ((n, 3), m) in the last image
    rendered from ``scene``; rows with a point behind the camera are NaN.

    Uses the scene's OpenGL camera (the average of its two eyes, as mono rendering does) and
    MuJoCo's frustum, whose half-width is set from the image aspect when it is 0.
    """
    cam = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])
    forward, up = np.array(cam.forward), np.array(cam.up)
    right = np.cross(forward, up)
    rel = np.atleast_2d(np.asarray(points, dtype=np.float64)) - np.array(cam.pos)
    depth = rel @ forward
    with np.errstate(divide="ignore", invalid="ignore"):
        xs = (rel @ right) * cam.frustum_near / depth
        ys = (rel @ up) * cam.frustum_near / depth
    bottom, top = cam.frustum_bottom, cam.frustum_top
    half = cam.frustum_width or 0.5 * width / height * (top - bottom)
    col = (xs - (cam.frustum_center - half)) / (2 * half) * width
    row = (1.0 - (ys - bottom) / (top - bottom)) * height
    out = np.column_stack([col, row])
    out[depth <= 0] = np.nan
    return out


def target_visit_times(grid_map: GridMap, t, x, y) -> np.ndarray:
    """Time (s) at which the robot's axle centre first enters each target's cell, in target
    order; inf for a target it never reaches. ``t, x, y``: the trajectory (s, m)."""
    s = grid_map.cell_size
    t = np.asarray(t, dtype=np.float64)
    rows, cols = np.floor(np.asarray(x) / s), np.floor(np.asarray(y) / s)
    visits = np.full(grid_map.n_targets, np.inf)
    for k, (r, c) in enumerate(grid_map.targets):
        inside = np.flatnonzero((rows == r) & (cols == c))
        if inside.size:
            visits[k] = t[inside[0]]
    return visits


@functools.lru_cache(maxsize=8)
def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one fixed-size bitmap font
        return ImageFont.load_default()


def caption_band_height(height: int) -> int:
    """Height (pixels) of the caption band at the top of a frame ``height`` pixels tall."""
    return max(16, height // 16)


def label_font(height: int):
    """The font of target numbers and other labels on a frame ``height`` pixels tall."""
    return _font(max(10, height // 24))


def caption_font(band: int):
    """The font of the caption in a band ``band`` pixels tall (`caption_band_height`)."""
    return _font(max(10, band * 2 // 3))


def draw_overlay(frame: np.ndarray, labels: list[tuple[str, float, float]], caption: str | None) -> np.ndarray:
    """Draw ``labels`` (text, column, row) centred at their pixels and ``caption`` on a dark band
    at the top of ``frame`` (uint8 RGB). Returns a new array."""
    from PIL import Image, ImageDraw

    height = frame.shape[0]
    if caption:
        band = caption_band_height(height)
        frame = frame.copy()
        frame[:band] = (frame[:band] * 0.35).astype(np.uint8)
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    font = label_font(height)
    for text, col, row in labels:
        if np.isfinite(col) and np.isfinite(row):
            draw.text((col, row), text, font=font, fill=(255, 255, 255), anchor="mm", stroke_width=LABEL_STROKE,
                      stroke_fill=(0, 0, 0))
    if caption:
        draw.text((8, band // 2), caption, font=caption_font(band), fill=(255, 255, 255), anchor="lm")
    return np.asarray(image)


def readable_labels(model: mujoco.MjModel, data: mujoco.MjData, scene: mujoco.MjvScene, targets: np.ndarray,
                    width: int, height: int, caption: bool) -> list[tuple[str, float, float]]:
    """(number, column, row) for each target whose number can be drawn on its marker: the marker's
    centre is in the image and in sight of the camera (`sight_is_clear`: no shelf, wall or robot
    in front of it), and the number's box clears the image of the robot (`ROBOT_BOX` projected)
    and, with a ``caption``, the caption band."""
    if not len(targets):
        return []
    cam = mujoco.mjv_averageCamera(scene.camera[0], scene.camera[1])
    eye = np.array(cam.pos)
    body = model.body(ROBOT_BODY).id
    robot = project(scene, data.xpos[body] + ROBOT_BOX @ data.xmat[body].reshape(3, 3).T, width, height)
    r_lo, r_hi = np.nanmin(robot, axis=0), np.nanmax(robot, axis=0)
    centres = data.geom_xpos[targets] + [0.0, 0.0, 0.005]
    pix = project(scene, centres, width, height)
    top = caption_band_height(height) if caption else 0
    font = label_font(height)
    out = []
    for i, ((col, row), centre) in enumerate(zip(pix, centres)):
        text = str(i + 1)
        if not (np.isfinite(col) and 0 <= col < width and top <= row < height):
            continue
        left, upper, right, lower = font.getbbox(text, anchor="mm", stroke_width=LABEL_STROKE)
        lo, hi = np.array([col + left, row + upper]), np.array([col + right, row + lower])
        if lo[1] < top or (np.all(hi >= r_lo) and np.all(lo <= r_hi)):
            continue
        if not sight_is_clear(model, data, eye, centre, targets[i : i + 1]):
            continue
        out.append((text, float(col), float(row)))
    return out


def render_frames(
    model: mujoco.MjModel,
    qpos: np.ndarray,
    *,
    camera: str = "top",
    width: int = WIDTH,
    height: int = HEIGHT,
    reference: np.ndarray | None = None,
    trail: bool = True,
    times: np.ndarray | None = None,
    visit_times: np.ndarray | None = None,
    caption: str | None = None,
    segmentation: bool = False,
    only: Sequence[int] | None = None,
) -> Iterator[np.ndarray]:
    """Render one RGB frame (uint8, height x width x 3) per row of ``qpos``.

    Args:
        camera: ``follow`` for the chase camera, or a camera name of the model (``top``).
        reference: (m, 2) waypoints in metres, drawn as a polyline; None draws none.
        trail: draw the path the robot body has followed up to each frame.
        times: simulated time of each frame (s); default one frame every ``SPEEDUP / FPS`` s.
            The chase camera's heading filter and the caption's clock run on it.
        visit_times: per target (in order), the time it is reached (`target_visit_times`): its
            marker is green before, grey after, and carries its number. None: markers as built.
        caption: text before the clock in the caption band, e.g. the planner's name; None: no
            caption.
        segmentation: yield, instead of RGB, the int32 (height x width) id of the geom seen at
            each pixel (-1 where none), without overlays: for tests of what a camera sees.
        only: render and yield just these rows (indices, in order), e.g. ``[-1]`` for a still of
            the last; the trail and the chase camera still follow every row before them.
    """
    qpos = np.atleast_2d(np.asarray(qpos, dtype=np.float64))
    if qpos.shape[1] != model.nq:
        raise ValueError(f"qpos rows have {qpos.shape[1]} entries, the model has nq = {model.nq}")
    times = np.arange(len(qpos)) * (SPEEDUP / FPS) if times is None else np.asarray(times, dtype=np.float64)
    if times.shape != (len(qpos),):
        raise ValueError(f"times has shape {times.shape}, expected ({len(qpos)},) (one per qpos row)")
    body = model.body(ROBOT_BODY).id
    adr = model.jnt_qposadr[model.body_jntadr[body]]
    if camera == "follow":
        yaw = 2.0 * np.arctan2(qpos[:, adr + 6], qpos[:, adr + 3])
        azimuth = smooth_heading(times, yaw)
        elevation = chase_elevations(model, qpos, times, azimuth)
    else:
        cam = model.camera(camera).id  # KeyError names the camera
    reference = None if reference is None else np.asarray(reference, dtype=np.float64).reshape(-1, 2)
    targets = _target_geoms(model)
    data = mujoco.MjData(model)
    line = max(1.0, height / 120)  # 4 px at 480 lines
    kept: list[np.ndarray] = []
    wanted = None if only is None else set(np.arange(len(qpos))[list(only)].tolist())
    with open_renderer(model, width, height) as renderer:
        if segmentation:
            renderer.enable_segmentation_rendering()
        for k, row in enumerate(qpos):
            here = row[adr : adr + 2].copy()
            if trail and (not kept or np.hypot(*(here - kept[-1])) >= TRAIL_STEP):
                kept.append(here)
            if wanted is not None and k not in wanted:
                continue
            data.qpos[:] = row
            mujoco.mj_forward(model, data)
            view = chase_camera(row[adr], row[adr + 1], azimuth[k], elevation[k]) if camera == "follow" else cam
            renderer.update_scene(data, camera=view)
            scene = renderer.scene
            if segmentation:
                ids = renderer.render()
                yield np.where(ids[..., 1] == mujoco.mjtObj.mjOBJ_GEOM, ids[..., 0], -1).astype(np.int32)
                continue
            if visit_times is not None:
                _colour_targets(scene, targets, np.asarray(visit_times) <= times[k])
            if reference is not None:
                _add_polyline(scene, reference, 0.01, 0.75 * line, REFERENCE_RGBA)
            if trail:
                _add_polyline(scene, np.array(kept + [here]), 0.03, line, TRAIL_RGBA)
            frame = renderer.render()
            if visit_times is None and caption is None:
                yield frame
            else:
                yield _annotate(frame, scene, model, data, targets, times[k], visit_times, caption)


def _annotate(frame, scene, model, data, targets, t: float, visit_times, caption: str | None) -> np.ndarray:
    """``frame`` with the target numbers that can be read (`readable_labels`, when ``visit_times``
    is given) and the caption band: ``caption``, the simulated time ``t`` and the targets reached
    by then."""
    height, width = frame.shape[:2]
    labels = []
    if visit_times is not None:
        labels = readable_labels(model, data, scene, targets, width, height, caption is not None)
    text = None
    if caption is not None:
        reached = "" if visit_times is None else (
            f"   targets {int(np.sum(np.asarray(visit_times) <= t))}/{len(targets)}")
        text = f"{caption}   t = {t:5.1f} s{reached}".strip()
    return draw_overlay(frame, labels, text)


def _target_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Geom ids of ``target_1`` .. ``target_K`` in target order."""
    ids = []
    while True:
        try:
            ids.append(model.geom(f"target_{len(ids) + 1}").id)
        except KeyError:
            return np.array(ids, dtype=np.int64)


def _colour_targets(scene: mujoco.MjvScene, targets: np.ndarray, visited: np.ndarray) -> None:
    """Paint the scene's target geoms green (not reached) or grey (``visited``, per target)."""
    colour = {int(g): (VISITED_RGBA if v else TARGET_RGBA) for g, v in zip(targets, visited)}
    for i in range(scene.ngeom):
        geom = scene.geoms[i]
        if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid in colour:
            geom.rgba[:] = colour[geom.objid]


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


def render_video(model: mujoco.MjModel, qpos: np.ndarray, path: str | os.PathLike, *, fps: float = FPS, **frames) -> FilePath:
    """Render ``qpos`` (one row per frame) with `render_frames` (keyword arguments ``frames``) and
    write it with `write_video`."""
    return write_video(render_frames(model, qpos, **frames), path, fps=fps)


def frame_size(grid_map: GridMap, camera: str) -> tuple[int, int]:
    """Default (width, height) of a video: 480 x 640 (portrait) for the top camera on a map with
    more rows than columns, so that the map fills the frame; 640 x 480 otherwise."""
    return (HEIGHT, WIDTH) if camera == "top" and grid_map.rows > grid_map.cols else (WIDTH, HEIGHT)


def _run_frames(grid_map: GridMap, path: Path, result, camera: str, fps: float, speedup: float,
                width: int | None, height: int | None, caption: str | None, model, only=None):
    """The frame times (s) and the frame iterator of `render_run`'s video (arguments as there;
    ``only`` as in `render_frames`)."""
    default_w, default_h = frame_size(grid_map, camera)
    width, height = width or default_w, height or default_h
    model = compile_scene(grid_map, path.start) if model is None else model
    times = frame_times(float(result.t[-1]), fps, speedup)
    qpos = trajectory_qpos(model, result.t, result.x, result.y, result.yaw, result.left, result.right, times)
    frames = render_frames(model, qpos, camera=camera, width=width, height=height,
                           reference=path.waypoints(grid_map), times=times,
                           visit_times=target_visit_times(grid_map, result.t, result.x, result.y),
                           caption="" if caption is None else caption, only=only)
    return times, frames


def render_run(
    grid_map: GridMap,
    path: Path,
    result,
    out: str | os.PathLike,
    *,
    camera: str = "top",
    fps: float = FPS,
    speedup: float = SPEEDUP,
    width: int | None = None,
    height: int | None = None,
    caption: str | None = None,
    model: mujoco.MjModel | None = None,
    progress=None,
) -> FilePath:
    """Video of a simulated run: ``result`` is a `simulate.SimResult` (or anything with arrays
    ``t, x, y, yaw, left, right``) of ``path`` on ``grid_map``; the reference is the path's
    waypoint polyline, the targets turn grey as the robot reaches them, and the caption band
    reads ``caption`` (e.g. the planner), the simulated time and the targets reached.
    ``speedup`` simulated seconds pass per video second; the frame size defaults to `frame_size`.
    ``model``: the scene the run used, if not the default ``compile_scene(grid_map, path.start)``.
    ``progress``: called with 1 after each frame (e.g. a tqdm bar's ``update``).
    """
    _, frames = _run_frames(grid_map, path, result, camera, fps, speedup, width, height, caption, model)
    if progress is not None:
        frames = _counted(frames, progress)
    return write_video(frames, out, fps=fps)


def render_still(
    grid_map: GridMap,
    path: Path,
    result,
    out: str | os.PathLike,
    *,
    at: float | None = None,
    camera: str = "top",
    width: int | None = None,
    height: int | None = None,
    caption: str | None = None,
    model: mujoco.MjModel | None = None,
) -> tuple[FilePath, float]:
    """One frame of `render_run`'s video as a PNG at ``out`` (through a temporary file and a
    rename): the frame at simulated time ``at`` (s; the last frame at or before it, None for the
    end of the run), with the trail, markers and caption it has in the video. Only that frame is
    rendered. Returns (the file, the frame's time in s)."""
    times = frame_times(float(result.t[-1]))
    k = len(times) - 1 if at is None else int(np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 1))
    _, frames = _run_frames(grid_map, path, result, camera, FPS, SPEEDUP, width, height, caption, model, only=[k])
    frame = next(frames)
    frames.close()
    with atomic_output(out) as tmp:
        imageio.imwrite(tmp, frame)
    return FilePath(out), float(times[k])


def _counted(frames: Iterator[np.ndarray], progress) -> Iterator[np.ndarray]:
    for frame in frames:
        yield frame
        progress(1)
