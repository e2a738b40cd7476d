"""MuJoCo scenes from grid maps: floor, boundary walls, box shelves, target markers and the Pioneer.

`build_scene` turns a `GridMap` into an `mujoco.MjSpec`: the robot spec is loaded from
``models/pioneer3dx/pioneer3dx.xml`` and the arena is built around it, so every robot name stays
as it is in that file (no attach prefixes). World frame: the map's, x along rows, y along columns,
z up, metres; cell (row, col) has its centre at (s * (row + 0.5), s * (col + 0.5)).

Geometry, and why the defaults are safe for turns in place. The planner turns the robot in place
(90 and 180 degrees) at cell centres, right next to shelves and to the arena border. Turning about
the axle midpoint, the chassis sweeps a disc of radius ``SWEEP_RADIUS`` = 0.2725 m (its tail tip;
computed from the mesh by ``make_chassis.sweep_radius``; the wheels reach only 0.212 m). A cell
centre is 0.25 m from its cell's edge, so shelves stop short of their obstacle cells by
``clearance`` on every side that faces a free cell, and the walls stand ``clearance`` outside the
grid border. With the default ``clearance`` = 0.08 m every shelf and wall face is at least
0.25 + 0.08 = 0.33 m from every free cell centre: 5.75 cm more than the sweep radius, which
covers a controller that stops up to 5 cm off the centre (the dissertation's arrival radius).

Collision bits: bit 0 (1) ground, bit 1 (2) obstacles. The floor has contype 1, shelves and walls
contype 2, all with conaffinity 0; the robot's wheels and caster have conaffinity 1 (ground only)
and its body conaffinity 2 (obstacles only). Target markers have contype = conaffinity = 0.

Export a scene to MJCF::

    python -m qlmujoco.scene models/maps/lars_map1.txt -o scene.xml [--start ROW COL HEADING]
    python -m qlmujoco.scene FILE.yaml|FILE.map --cell-size 0.5 --targets R,C ... -o scene.xml

(a ROS map_server or MovingAI map, converted by `qlmujoco.map_import`).

The exported file holds the chassis mesh inline (vertex and face lists), so it loads from any
working directory with ``mujoco.MjModel.from_xml_path`` and needs no files beside it.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path as FilePath

import mujoco
import numpy as np

from .energy import PIONEER_FRICTION, Friction
from .files import write_text
from .grid import GridMap, MapError
from .model_files import MODELS_DIR
from .path import Pose

ROBOT_DIR = MODELS_DIR / "pioneer3dx"
"""The Pioneer's MJCF folder: ``models/pioneer3dx/`` of a checkout, ``qlmujoco/models/pioneer3dx/`` installed."""
ROBOT_XML = ROBOT_DIR / "pioneer3dx.xml"

ROBOT_BODY = "chassis"
LEFT_ACTUATOR = "left_wheel_vel"
RIGHT_ACTUATOR = "right_wheel_vel"
LEFT_JOINT = "left_wheel"
RIGHT_JOINT = "right_wheel"

SWEEP_RADIUS = 0.2725
"""Radius of the disc the robot sweeps turning in place about its axle midpoint, m (the chassis
tail tip; ``make_chassis.sweep_radius`` of the mesh; a test checks the two agree)."""

DEFAULT_CLEARANCE = 0.08
"""Gap between a shelf face and its obstacle cells' edge, and between the grid border and the
walls, m. 0.25 + 0.08 = 0.33 m > SWEEP_RADIUS = 0.2725 m, a margin of 5.75 cm."""
DEFAULT_SHELF_HEIGHT = 0.5
"""Height of shelves and walls, m."""
DEFAULT_TIMESTEP = 0.01
"""Physics time step, s (integrator implicitfast). Every metric of the lars_map1 benchmark tour
is within 2.1 % of its value at 0.625 ms (models/pioneer3dx/README.md, "Time step")."""
WALL_THICKNESS = 0.1
"""Thickness of the boundary walls, m."""

GROUND_BIT = 1
OBSTACLE_BIT = 2

def top_camera_aspect(grid_map: GridMap) -> float:
    """Image width / height that the ``top`` camera is framed for: 3 / 4 (480 x 640) for a map
    with more rows than columns, 4 / 3 (640 x 480) otherwise (`render.frame_size`)."""
    return 3 / 4 if grid_map.rows > grid_map.cols else 4 / 3

_TARGET_COLOURS = (
    (0.10, 0.75, 0.25, 1.0),
    (0.15, 0.45, 0.95, 1.0),
    (0.95, 0.70, 0.10, 1.0),
    (0.80, 0.25, 0.85, 1.0),
    (0.10, 0.80, 0.80, 1.0),
    (0.95, 0.45, 0.25, 1.0),
    (0.55, 0.75, 0.15, 1.0),
    (0.60, 0.40, 0.25, 1.0),
)


@dataclass(frozen=True)
class Box:
    """An axis-aligned box footprint in the world frame: x0 <= x <= x1, y0 <= y <= y1 (metres)."""

    x0: float
    y0: float
    x1: float
    y1: float


def merge_rectangles(mask: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover the True cells of a 2-D bool array with disjoint rectangles, greedily.

    Scanning in row-major order, each uncovered True cell starts a rectangle that grows along the
    row as far as it can, then down while the whole run below is True and uncovered.

    Returns:
        (r0, c0, r1, c1) per rectangle, half-open: rows r0..r1-1, columns c0..c1-1.
    """
    mask = np.asarray(mask, dtype=bool)
    covered = np.zeros_like(mask)
    rows, cols = mask.shape
    rects = []
    for r in range(rows):
        for c in range(cols):
            if not mask[r, c] or covered[r, c]:
                continue
            c1 = c
            while c1 < cols and mask[r, c1] and not covered[r, c1]:
                c1 += 1
            r1 = r + 1
            while r1 < rows and np.all(mask[r1, c:c1]) and not np.any(covered[r1, c:c1]):
                r1 += 1
            covered[r:r1, c:c1] = True
            rects.append((r, c, r1, c1))
    return rects


def _strip_bounds(n: int, cell: float, clearance: float) -> np.ndarray:
    """Edges of the 3 * n strips along one axis: each cell splits into [low clearance strip,
    middle, high clearance strip]. Returns (3 * n + 1,) coordinates in metres."""
    k = np.arange(n)[:, None] * cell
    edges = np.hstack([k, k + clearance, k + cell - clearance]).reshape(-1)
    return np.append(edges, n * cell)


def shelf_boxes(grid_map: GridMap, clearance: float = DEFAULT_CLEARANCE) -> list[Box]:
    """Shelf footprints: the obstacle cells shrunk by ``clearance`` (m) away from free cells.

    The footprint is the set of points whose square neighbourhood of half-size ``clearance`` lies
    inside obstacle cells (or outside the grid), so every face that looks onto a free cell stands
    ``clearance`` back from the cell edge, while obstacle cells that touch stay one solid shelf.
    Each cell is split into three strips per axis (clearance, middle, clearance); a strip piece
    is in the footprint if the cells it borders are obstacles; the pieces are merged into boxes
    with `merge_rectangles`. A shelf that reaches the grid border is extended to the wall's inner
    face, ``clearance`` outside the border, so no slot is left between shelf and wall.
    """
    s = grid_map.cell_size
    if not 0 <= clearance < s / 2:
        raise ValueError(f"clearance must be in [0, {s / 2}) m for {s} m cells, got {clearance}")
    rows, cols = grid_map.shape
    padded = np.ones((rows + 2, cols + 2), dtype=bool)  # outside the grid counts as obstacle
    padded[1:-1, 1:-1] = grid_map.obstacles
    fine = np.zeros((3 * rows, 3 * cols), dtype=bool)
    for a, dr in enumerate((-1, 0, 1)):
        for b, dc in enumerate((-1, 0, 1)):
            ok = grid_map.obstacles.copy()
            ok &= padded[1 + dr : rows + 1 + dr, 1 : cols + 1]
            ok &= padded[1 : rows + 1, 1 + dc : cols + 1 + dc]
            ok &= padded[1 + dr : rows + 1 + dr, 1 + dc : cols + 1 + dc]
            fine[a::3, b::3] = ok
    xs = _strip_bounds(rows, s, clearance)
    ys = _strip_bounds(cols, s, clearance)
    x_max, y_max = grid_map.extent
    boxes = []
    for r0, c0, r1, c1 in merge_rectangles(fine):
        x0, x1, y0, y1 = xs[r0], xs[r1], ys[c0], ys[c1]
        if x1 - x0 <= 1e-9 or y1 - y0 <= 1e-9:
            continue  # a zero-width strip (clearance 0)
        boxes.append(
            Box(
                x0=-clearance if r0 == 0 else x0,
                y0=-clearance if c0 == 0 else y0,
                x1=x_max + clearance if r1 == 3 * rows else x1,
                y1=y_max + clearance if c1 == 3 * cols else y1,
            )
        )
    return boxes


def _yaw_quat(yaw: float) -> list[float]:
    return [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]


def _default_start(grid_map: GridMap) -> Pose:
    r, c = grid_map.free_cells[0]
    return Pose(r, c, 0)


def _check_start(grid_map: GridMap, start: Pose) -> None:
    if not grid_map.in_bounds(start.cell):
        raise ValueError(f"start: cell {start.cell} lies outside the {grid_map.rows} x {grid_map.cols} grid")
    if grid_map.obstacles[start.cell]:
        raise ValueError(f"start: cell {start.cell} is an obstacle of {grid_map.name}")
    if start.heading not in (0, 1, 2, 3):
        raise ValueError(f"start: heading must be 0, 1, 2 or 3, got {start.heading}")


def add_grid_obstacles(
    spec: mujoco.MjSpec,
    grid_map: GridMap,
    *,
    origin: tuple[float, float] = (0.0, 0.0),
    clearance: float = DEFAULT_CLEARANCE,
    shelf_height: float = DEFAULT_SHELF_HEIGHT,
    label: str = "",
) -> None:
    """Add ``grid_map``'s shelves and boundary walls to ``spec``'s world, the grid's corner (row 0,
    col 0 outer edge) at world ``origin`` (x, y) in metres: the same geometry as `build_scene`
    (shelves from `shelf_boxes` set back by ``clearance``, walls ``clearance`` outside the border,
    collision bit 1 only), for scenes that hold several grids (the fleet's floors).

    Geoms are named ``wall_<label><side>`` and ``shelf_<label><i>`` so that `obstacle_geom_ids`
    finds them.
    """
    if not shelf_height > 0:
        raise ValueError(f"shelf_height must be positive, got {shelf_height}")
    boxes = shelf_boxes(grid_map, clearance)  # validates clearance
    ox, oy = origin
    x_max, y_max = grid_map.extent
    cx, cy = ox + x_max / 2, oy + y_max / 2
    obstacle = dict(type=mujoco.mjtGeom.mjGEOM_BOX, contype=OBSTACLE_BIT, conaffinity=0, group=0)
    h, c, t = shelf_height / 2, clearance, WALL_THICKNESS
    walls = {
        "top": ([ox - c - t / 2, cy, h], [t / 2, y_max / 2 + c + t, h]),
        "bottom": ([ox + x_max + c + t / 2, cy, h], [t / 2, y_max / 2 + c + t, h]),
        "left": ([cx, oy - c - t / 2, h], [x_max / 2 + c, t / 2, h]),
        "right": ([cx, oy + y_max + c + t / 2, h], [x_max / 2 + c, t / 2, h]),
    }
    world = spec.worldbody
    for side, (pos, size) in walls.items():
        world.add_geom(name=f"wall_{label}{side}", pos=pos, size=size, rgba=[0.55, 0.57, 0.60, 1], **obstacle)
    for i, b in enumerate(boxes):
        world.add_geom(
            name=f"shelf_{label}{i}", pos=[ox + (b.x0 + b.x1) / 2, oy + (b.y0 + b.y1) / 2, h],
            size=[(b.x1 - b.x0) / 2, (b.y1 - b.y0) / 2, h], rgba=[0.62, 0.45, 0.28, 1], **obstacle,
        )


def build_scene(
    grid_map: GridMap,
    start: Pose | None = None,
    *,
    clearance: float = DEFAULT_CLEARANCE,
    shelf_height: float = DEFAULT_SHELF_HEIGHT,
    timestep: float = DEFAULT_TIMESTEP,
    friction: Friction = PIONEER_FRICTION,
) -> mujoco.MjSpec:
    """The MuJoCo scene of ``grid_map`` with the Pioneer 3-DX at ``start``.

    Args:
        grid_map: the map; its cell size sets the scale.
        start: the robot's start pose (cell centre, yaw = heading * pi / 2); default: the first
            free cell in row-major order, heading 0.
        clearance: shelf faces stand this far (m) back from their obstacle cells' edges where they
            face free cells, and the walls this far outside the grid border; see the module
            docstring for why 0.08 m is safe for turns in place.
        shelf_height: height of shelves and walls, m.
        timestep: physics time step, s.
        friction: the wheels' rolling resistance and tyre scrub and the caster's resistance
            (`energy.Friction`; default: the values in ``pioneer3dx.xml``).

    Returns:
        An uncompiled spec: geoms ``floor``, ``wall_top`` / ``wall_bottom`` (x = 0 / x = max side,
        the map text's first / last row), ``wall_left`` / ``wall_right`` (y = 0 / y = max side),
        ``shelf_0`` .. ``shelf_<n-1>``, ``target_1`` .. ``target_<k>`` (in target order),
        cameras ``top`` and ``follow``, and the robot's body ``chassis``.
    """
    start = _default_start(grid_map) if start is None else start
    _check_start(grid_map, start)
    if not shelf_height > 0:
        raise ValueError(f"shelf_height must be positive, got {shelf_height}")
    if not timestep > 0:
        raise ValueError(f"timestep must be positive, got {timestep}")
    shelf_boxes(grid_map, clearance)  # validates clearance before any work

    if not isinstance(friction, Friction):
        raise ValueError(f"friction must be an energy.Friction, got {type(friction).__name__}")
    spec = load_robot_spec(friction)
    spec.modelname = f"{grid_map.name} pioneer3dx"
    set_scene_options(spec, timestep, offscreen=(1280, 960))

    s = grid_map.cell_size
    x_max, y_max = grid_map.extent
    cx, cy = x_max / 2, y_max / 2
    world = spec.worldbody

    # Floor: a checker of one-cell squares, its texture anchored on a multiple of two cells.
    add_floor_material(spec, s)
    half = max(x_max, y_max) / 2 + 1.0
    fx, fy = 2 * s * np.round(cx / (2 * s)), 2 * s * np.round(cy / (2 * s))
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half + abs(fx - cx), half + abs(fy - cy), 0.05],
        pos=[fx, fy, 0], material="floor", contype=GROUND_BIT, conaffinity=0,
    )
    world.add_light(pos=[cx, cy, 6.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    diffuse=[0.6, 0.6, 0.6], castshadow=False)

    add_grid_obstacles(spec, grid_map, clearance=clearance, shelf_height=shelf_height)
    c, t = clearance, WALL_THICKNESS
    for k, cell in enumerate(grid_map.targets):
        x, y = grid_map.cell_to_world(cell)
        world.add_geom(
            name=f"target_{k + 1}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[x, y, 0.002],
            size=[0.4 * s, 0.002, 0], rgba=list(_TARGET_COLOURS[k % len(_TARGET_COLOURS)]),
            contype=0, conaffinity=0, group=1,
        )

    # The top camera looks straight down with the map as in its text file: image right = +y
    # (columns), image down = +x (rows), like paths.png. High enough to frame the walls in an
    # image of `top_camera_aspect` (width / height).
    # The walls' tops (and a 0.15 m margin) fill the image below its top 1/16, which is left for
    # the video's caption band (render.render_frames): v is the half-height of the view at the
    # walls' top, the camera stands that far above them and v / 16 towards -x.
    fovy = 45.0
    half_w = y_max / 2 + c + t + 0.15
    half_h = (x_max / 2 + c + t + 0.15) * 16 / 15
    v = max(half_h, half_w / top_camera_aspect(grid_map))
    height = shelf_height + v / np.tan(np.radians(fovy / 2))
    world.add_camera(name="top", pos=[cx - v / 16, cy, height], quat=_xyaxes_quat([0, 1, 0], [-1, 0, 0]), fovy=fovy)

    chassis = spec.body(ROBOT_BODY)
    x, y = grid_map.cell_to_world(start.cell)
    chassis.pos = [x, y, 0.0]
    chassis.quat = _yaw_quat(start.yaw)
    # A chase camera fixed to the chassis, 2.4 m behind and above it, pitched 55 degrees down (see
    # qlmujoco.render for why that sees over the shelves). Videos use a smoothed free camera
    # at the same place instead (render.chase_camera), which does not jerk on turns in place.
    e = np.radians(55.0)
    chassis.add_camera(
        name="follow", pos=[-2.4 * np.cos(e), 0.0, 0.15 + 2.4 * np.sin(e)], fovy=50.0,
        quat=_xyaxes_quat([0, -1, 0], [np.sin(e), 0, np.cos(e)]),
    )
    return spec


def set_scene_options(spec: mujoco.MjSpec, timestep: float, offscreen: tuple[int, int]) -> None:
    """The physics and rendering options every scene of the package shares: ``timestep`` (s) with
    implicitfast, elliptic cones with impratio 10, an off-screen buffer of ``offscreen`` (width,
    height) pixels and a soft headlight."""
    spec.meshdir = str(ROBOT_DIR / "assets")
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # Elliptic friction cones: with the default pyramidal cones the wheel torque chatters by
    # +-0.09 N m from step to step while cruising (mean right, clipped power 30 % too high).
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    # Friction 10x stiffer than the normal force's regularisation, MuJoCo's advice for elliptic
    # cones against creep (on the lars_map1 benchmark tour impratio 1 moves no energy by 0.1 %).
    spec.option.impratio = 10.0
    spec.visual.global_.offwidth, spec.visual.global_.offheight = offscreen
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.5, 0.5, 0.5]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]


def add_floor_material(spec: mujoco.MjSpec, cell_size: float) -> None:
    """Add the material ``floor``: a grey checker whose squares are ``cell_size`` (m) wide."""
    spec.add_texture(
        name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.80, 0.80, 0.78], rgb2=[0.70, 0.70, 0.68], width=64, height=64,
    )
    floor_mat = spec.add_material(name="floor", texrepeat=[1 / cell_size, 1 / cell_size], texuniform=True)
    floor_mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"


WHEEL_SENSORS = ("left_wheel_torque", "right_wheel_torque", "left_wheel_speed", "right_wheel_speed")
"""The robot's wheel sensors (pioneer3dx.xml), adjacent in ``sensordata`` in this order: what the
drive-train energy model reads for every physics step."""
WHEEL_HISTORY = 10
"""Samples of `WHEEL_SENSORS` that MuJoCo keeps in ``MjData.history`` (sensor ``nsample``, MuJoCo 3.5
and later): one ``mj_step(model, data, nstep)`` call of up to this many steps leaves every step's
wheel torque and speed there for the energy (`qlmujoco.simulate`), where stepping one step at a
time from Python to copy them cost as much as the physics."""
ARC_SCRUB = "arc_scrub"
"""A custom numeric (``Friction.arc_scrub``, ``Friction.scrub_torque()``) in scenes whose tyre
scrub is not charged in full on arcs; `qlmujoco.simulate` then sets the ``tyre_scrub`` tendon's
friction at every control period (absent: the tendon keeps its friction)."""
CONTACT_SENSOR = "chassis_contact"
"""A ``contact`` sensor (MuJoCo 3.3 and later) that counts the chassis collision geom's contacts.
The chassis collides with shelves and walls only (see the collision bits), so a non-zero value is
a robot-obstacle contact; `qlmujoco.simulate` reads it instead of scanning every contact."""


def load_robot_spec(friction: Friction = PIONEER_FRICTION) -> mujoco.MjSpec:
    """``pioneer3dx.xml`` as a spec, with ``friction`` written into the wheel hinges (the wheels'
    and the caster's rolling resistance) and the ``tyre_scrub`` tendon, the wheel
    sensors' history (`WHEEL_HISTORY`) and the chassis contact sensor (`CONTACT_SENSOR`) where the
    installed MuJoCo has them (the simulation falls back to per-step logging and a contact scan)."""
    spec = mujoco.MjSpec.from_file(str(ROBOT_XML))
    for side in ("left", "right"):
        wheel = spec.geom(f"{side}_wheel_collision")
        spec.joint(f"{side}_wheel").frictionloss = friction.hinge_frictionloss(wheel.size[0])
    spec.tendon("tyre_scrub").frictionloss = friction.tendon_frictionloss()
    if friction.arc_scrub != 1.0:
        spec.add_numeric(name=ARC_SCRUB, data=[friction.arc_scrub, friction.scrub_torque()])
    for name in WHEEL_SENSORS:
        sensor = spec.sensor(name)
        if hasattr(sensor, "nsample"):
            sensor.nsample = WHEEL_HISTORY
    if hasattr(mujoco.mjtSensor, "mjSENS_CONTACT"):
        # intprm: data "found" (1), no reduction (0), one slot: the number of contacts found
        spec.add_sensor(name=CONTACT_SENSOR, type=mujoco.mjtSensor.mjSENS_CONTACT,
                        objtype=mujoco.mjtObj.mjOBJ_GEOM, objname="chassis_collision", intprm=[1, 0, 1])
    return spec


def robot_scene(friction: Friction = PIONEER_FRICTION, timestep: float = DEFAULT_TIMESTEP) -> mujoco.MjSpec:
    """The robot alone on an endless floor (the scene of ``models/pioneer3dx/scene.xml``, with the
    scenes' options and ``friction``), at the origin facing +x: for measurements of the robot
    itself, e.g. `qlmujoco.simulate.straight_line_power`."""
    if not timestep > 0:
        raise ValueError(f"timestep must be positive, got {timestep}")
    spec = load_robot_spec(friction)
    spec.modelname = "pioneer3dx on a floor"
    set_scene_options(spec, timestep, offscreen=(640, 480))
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            contype=GROUND_BIT, conaffinity=0)
    return spec


def _xyaxes_quat(x_axis, y_axis) -> list[float]:
    """Quaternion (w, x, y, z) of the frame with the given x and y axes."""
    x_axis = np.asarray(x_axis, float) / np.linalg.norm(x_axis)
    y_axis = np.asarray(y_axis, float)
    y_axis = y_axis - x_axis * (x_axis @ y_axis)
    y_axis /= np.linalg.norm(y_axis)
    mat = np.column_stack([x_axis, y_axis, np.cross(x_axis, y_axis)])
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.reshape(-1))
    return quat.tolist()


def compile_scene(grid_map: GridMap, start: Pose | None = None, **kw) -> mujoco.MjModel:
    """`build_scene` then compile; keyword arguments are those of `build_scene`."""
    return build_scene(grid_map, start, **kw).compile()


def set_robot_pose(model: mujoco.MjModel, data: mujoco.MjData, x: float, y: float, yaw: float) -> None:
    """Put the robot at world (x, y) in metres with heading ``yaw`` (rad, 0 faces +x), resting on
    the floor; zero every velocity and run mj_forward."""
    body = model.body(ROBOT_BODY).id
    joint = model.body_jntadr[body]
    adr = model.jnt_qposadr[joint]
    data.qpos[adr : adr + 3] = [x, y, model.qpos0[adr + 2]]
    data.qpos[adr + 3 : adr + 7] = _yaw_quat(yaw)
    data.qvel[:] = 0.0
    data.qacc_warmstart[:] = 0.0
    mujoco.mj_forward(model, data)


def obstacle_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the shelf and wall geoms (names ``shelf_*`` and ``wall_*``), int array."""
    names = [model.geom(i).name for i in range(model.ngeom)]
    return np.array([i for i, n in enumerate(names) if n.startswith(("shelf_", "wall_"))], dtype=np.int64)


def robot_geom_ids(model: mujoco.MjModel) -> np.ndarray:
    """Ids of every geom on the robot (the chassis body and its descendants), int array."""
    root = model.body(ROBOT_BODY).id
    bodies = [b for b in range(model.nbody) if _descends_from(model, b, root)]
    return np.flatnonzero(np.isin(model.geom_bodyid, bodies)).astype(np.int64)


def _descends_from(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != root and body != 0:
        body = model.body_parentid[body]
    return body == root


def scene_xml(spec: mujoco.MjSpec) -> str:
    """MJCF text of ``spec`` with the chassis mesh written inline, so the file stands alone."""
    model = spec.compile()
    spec = spec.copy()
    spec.meshdir = ""
    for mesh in spec.meshes:
        if not mesh.file:
            continue
        m_id = model.mesh(mesh.name).id
        v0, nv = model.mesh_vertadr[m_id], model.mesh_vertnum[m_id]
        f0, nf = model.mesh_faceadr[m_id], model.mesh_facenum[m_id]
        # Compiled vertices are re-centred on the mesh's centroid and principal axes; map them
        # back so the inline mesh keeps the file's coordinates.
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.mesh_quat[m_id])
        verts = model.mesh_vert[v0 : v0 + nv].astype(np.float64) @ rot.reshape(3, 3).T + model.mesh_pos[m_id]
        mesh.file = ""
        mesh.uservert = verts.reshape(-1).tolist()
        mesh.userface = model.mesh_face[f0 : f0 + nf].reshape(-1).tolist()
    return spec.to_xml()


def write_scene_xml(spec: mujoco.MjSpec, path: str | os.PathLike) -> FilePath:
    """Write ``scene_xml(spec)`` to ``path`` through a temporary file and a rename."""
    write_text(path, scene_xml(spec))
    return path


def main(argv: list[str] | None = None) -> int:
    from .cli import OneLineParser

    parser = OneLineParser(
        prog="python -m qlmujoco.scene", description="Export the MuJoCo scene of a grid map to MJCF."
    )
    parser.add_argument("map", help="map file, or a shipped map's name (lars_map1), or a ROS map_server .yaml or "
                        "MovingAI .map file (with --cell-size and --targets)")
    parser.add_argument("-o", "--out", required=True, help="output MJCF path")
    parser.add_argument("--start", nargs=3, type=int, metavar=("ROW", "COL", "HEADING"),
                        help="robot start pose (default: first free cell, heading 0)")
    parser.add_argument("--clearance", type=float, default=DEFAULT_CLEARANCE,
                        help=f"shelf and wall clearance, m (default {DEFAULT_CLEARANCE})")
    parser.add_argument("--shelf-height", type=float, default=DEFAULT_SHELF_HEIGHT,
                        help=f"shelf and wall height, m (default {DEFAULT_SHELF_HEIGHT})")
    parser.add_argument("--timestep", type=float, default=DEFAULT_TIMESTEP,
                        help=f"physics time step, s (default {DEFAULT_TIMESTEP})")
    imported = parser.add_argument_group("maps from real robots (qlmujoco.map_import)")
    imported.add_argument("--cell-size", type=float, default=None, help="cell size of the converted grid, m")
    imported.add_argument("--targets", nargs="+", default=None, metavar="R,C", help="targets, cells of the converted grid")
    imported.add_argument("--robot-radius", type=float, default=None, help="inflation radius, m")
    imported.add_argument("--tile-size", type=float, default=None, help="size of a MovingAI tile, m")
    args = parser.parse_args(argv)
    from .map_import import load_any_map, parse_cell

    try:
        targets = None if args.targets is None else [parse_cell(t) for t in args.targets]
        grid_map = load_any_map(args.map, args.cell_size, targets, robot_radius=args.robot_radius,
                                tile_size=args.tile_size)
    except (MapError, ValueError) as exc:
        parser.exit(2, f"error: map: {exc}\n")
    try:
        start = Pose(*args.start) if args.start else None
        spec = build_scene(grid_map, start, clearance=args.clearance, shelf_height=args.shelf_height,
                           timestep=args.timestep)
        path = write_scene_xml(spec, args.out)
    except ValueError as exc:
        parser.exit(2, f"error: {exc}\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
