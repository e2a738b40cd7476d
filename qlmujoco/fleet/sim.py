"""The fleet in MuJoCo: both floors side by side, one Pioneer 3-DX per robot, grid runs driven.

Scene (`build_fleet_spec`). Floor f of the library is a grid whose corner sits at
``(0, f * (cols + FLOOR_GAP) * s)``: rows along +x, columns along +y as in `qlmujoco.scene`, floor
1 to the right of floor 0 seen from the camera ``fleet_top`` (image right = +y, image down = +x,
so the image reads like the map file). Shelves and walls come from `scene.add_grid_obstacles`;
service bays, delivery points and access channels are flat discs (no collision); robot ``i`` is
``pioneer3dx.xml`` attached with the name prefix ``robot<i>_`` and its own chassis colour
(`ROBOT_COLOURS`). Robot chassis collide with one another (bit 2, `CHASSIS_BIT`) as well as with
shelves, so robot-robot contacts are real contacts, and they are counted.

Cell size. The dissertation's simulation used 70 x 70 unit cells for 50 x 50 unit robots (section
3.4.2), cells 1.4 times the robot's width; with the Pioneer 3-DX's 0.381 m width (datasheet,
models/pioneer3dx/README.md) that is ``DISSERTATION_CELL_SIZE`` = 0.533 m. The Pioneer turns about its
axle, and its tail reaches 0.2725 m behind it (`scene.SWEEP_RADIUS`), more than half such a cell:
two robots standing back to back in neighbouring cells overlap by 2 x 0.2725 - 0.533 = 1.2 cm, and
a robot turning in place next to another can sweep into it. Cells of at least 2 x 0.2725 =
0.545 m rule both out, so the default, ``DEFAULT_CELL_SIZE``, is 0.6 m: `python -m
qlmujoco.fleet.sim --robots 1 3 5 9 --runs 2 --cell-size 0.5334 0.6` gave robot-robot contacts in 4
of 8 multi-robot runs at 0.533 m and none in 16 runs at 0.6 m (runs about 10 % longer). Pass
``cell_size=DISSERTATION_CELL_SIZE`` to see what the dissertation's proportion costs.

Execution (`simulate_fleet`). A `executor.FleetRun`'s grid time steps are executed in lockstep:
in step k every robot that moves drives from its cell centre at k to its cell centre at k + 1
with its own `control.VectorFieldController` (turning in place first if it must); step k + 1
starts when every mover has arrived (the control point within the arrival radius of a point
``LOOKAHEAD`` beyond the next centre, so the axle stops on the centre). Waiting robots hold
still. A robot that follows another into the cell it is leaving waits until the other is
`FOLLOW_GAP` cells away (an action dependency, as in Hoenig et al. 2019, "Persistent and robust
execution of MAPF schedules in warehouses", IEEE RA-L 4(2)); robots that follow each other round
a cycle all go at once. A channel move is an elevator ride: the robot leaves its channel cell at
once (it is parked off the floor) and appears on the other floor's channel cell, same heading, at
the end of the step, which lasts at least `ELEVATOR_CELLS` cells' drive (assumed: one). With lifts
as resources (`lifts`, a robot in a car has node -1) the ride is a timed hold: the robot is parked
from the step it boards until the end of the step it leaves the car, and every step with a robot in
a car lasts at least that long too. A robot
that has finished leaves the floor the same way (the fleet's rule: finished robots occupy no
cell).

Each robot's wheel commands pass through its own `drive.DriveLoop` (the firmware's acceleration
limits and the command latency, as in `simulate.simulate`); a mover has arrived when its
controller is done and it has come to rest. The scene's friction is `energy.Friction`'s.

Metrics per run: physical success (every step completed within its time limit, no MuJoCo
warning, no robot-robot and no robot-shelf contact), simulated time, per robot: distance,
mechanical energy (``integral max(0, tau w) dt`` per wheel), motor and battery energy
(`energy.wheel_power` at every physics step, plus the electronics' draw while the robot is on
the floor; `energy.DriveTrain`), robot-robot contact events (a pair of robots touching in a
control period after one in which they did not), robot-shelf contact events and MuJoCo's
warning counters.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace

import mujoco
import numpy as np

from ..control import LOOKAHEAD, SPEED, VectorFieldController
from ..drive import PIONEER_DRIVE_LOOP, DriveLoop, DriveLoopState
from ..energy import PIONEER_DRIVE_TRAIN, PIONEER_FRICTION, DriveTrain, Friction, applied_torque, wheel_power
from ..grid import GridMap
from ..render import (FPS, SPEEDUP, caption_band_height, caption_font, draw_overlay, frame_times,
                      open_renderer, project, write_video)
from ..scene import (
    DEFAULT_CLEARANCE,
    DEFAULT_SHELF_HEIGHT,
    DEFAULT_TIMESTEP,
    GROUND_BIT,
    OBSTACLE_BIT,
    WALL_THICKNESS,
    _xyaxes_quat,
    _yaw_quat,
    add_floor_material,
    add_grid_obstacles,
    load_robot_spec,
    set_scene_options,
)
from ..simulate import REST_SPEED, SETTLE_LIMIT, servo_damping
from .executor import FleetRun
from .layout import Library
from .lifts import lift_caption
from .tasks import CARRY, DONE, TO_BAY

P3DX_WIDTH = 0.381
"""Pioneer 3-DX body width, m (Adept MobileRobots datasheet; models/pioneer3dx/README.md)."""
CELL_TO_ROBOT_WIDTH = 1.4
"""Cell edge / robot width in the dissertation's simulation (70 / 50 units, section 3.4.2)."""
DISSERTATION_CELL_SIZE = CELL_TO_ROBOT_WIDTH * P3DX_WIDTH
"""The dissertation's proportion for the Pioneer, m: 1.4 x 0.381 = 0.5334 m (too small, module docstring)."""
DEFAULT_CELL_SIZE = 0.6
"""Default cell edge of the fleet scene, m: the smallest round size above 2 x `scene.SWEEP_RADIUS`
= 0.545 m, with 2.75 cm to spare on each side (module docstring)."""
FLOOR_GAP = 1
"""Cells of empty space between the two floors (their walls stand in it)."""
CHASSIS_BIT = 4
"""Collision bit of the robots' chassis: they collide with each other (and, via bit 2, shelves)."""
ELEVATOR_CELLS = 1.0
"""A grid step with an elevator ride lasts at least as long as driving this many cells at
`SPEED` (assumed: one cell, 0.6 m at 0.12 m/s = 5.0 s in the default cells)."""
CONTROL_HZ = 20.0
"""Control rate, Hz (as `simulate.CONTROL_HZ`)."""
FOLLOW_GAP = 0.6
"""A robot that moves into the cell another robot is leaving in the same grid step starts only
once the leaver's axle is this many cells from that cell's centre: the leaver has finished
turning and cleared the way. (Two robots moving at right angles, one into the cell the other
leaves, come within about 0.3 m of each other's outline otherwise; 0.6 cells = 0.32 m.)"""
STEP_TIME_FACTOR, STEP_TIME_MARGIN = 3.0, 5.0
"""A grid step fails when a mover has not arrived after ``(3 x nominal + 5 s) x (1 + c)``
(nominal: one cell at `SPEED` plus a half turn at ``SPEED / LOOKAHEAD``; c: the longest chain
of robots each waiting for the one ahead, `FOLLOW_GAP`)."""

ROBOT_COLOURS = (
    (0.10, 0.30, 0.95), (0.95, 0.80, 0.05), (0.55, 0.20, 0.80), (0.95, 0.50, 0.05),
    (0.05, 0.75, 0.80), (0.90, 0.20, 0.65), (0.45, 0.28, 0.12), (0.15, 0.15, 0.40),
    (0.97, 0.97, 0.97), (0.15, 0.15, 0.15), (0.75, 0.75, 0.20), (0.45, 0.65, 0.95),
    (0.65, 0.40, 0.40), (0.40, 0.55, 0.40), (0.60, 0.60, 0.60), (0.98, 0.70, 0.50),
)
"""Chassis colour (RGB) of robot i (cycled beyond 16); none is the markers' red, green or pale
blue, so a marker in a robot's colour cannot be mistaken for a bay's state."""
BAY_WAITING_RGBA = (0.85, 0.10, 0.10, 1.0)
"""A service bay that still has a book to be picked up (the dissertation's video: red)."""
BAY_EMPTY_RGBA = (0.10, 0.60, 0.20, 1.0)
"""A service bay with no book left (green)."""
DELIVERY_RGBA = (0.72, 0.82, 0.95, 1.0)
"""A delivery point nobody is carrying a book to (pale blue; Figure 14 draws them blue)."""
CHANNEL_RGBA = (0.85, 0.45, 0.85, 1.0)
PARK_X = -30.0
"""Robots off the floor (riding an elevator, finished) wait at x = PARK_X, y = -2 i metres."""

WIDTH, HEIGHT = 960, 448
"""Default video frame size, pixels (multiples of 16), caption band included."""
FLOOR_NAMES = ("first floor (floor 0)", "second floor (floor 1)")
"""The video's floor labels: the dissertation's names, and the map file's ``floor: N`` numbers."""


def robot_colour(i: int) -> tuple[float, float, float, float]:
    """RGBA of robot ``i``."""
    return (*ROBOT_COLOURS[i % len(ROBOT_COLOURS)], 1.0)


def floor_origin(library: Library, floor: int, cell_size: float) -> tuple[float, float]:
    """World (x, y) of floor ``floor``'s grid corner, m."""
    return 0.0, floor * (library.cols + FLOOR_GAP) * cell_size


def node_xy(library: Library, node: int, cell_size: float) -> tuple[float, float]:
    """World (x, y) of the centre of ``node``'s cell, m."""
    f, r, c = library.cell(node)
    ox, oy = floor_origin(library, f, cell_size)
    return ox + cell_size * (r + 0.5), oy + cell_size * (c + 0.5)


def _check_cell_size(cell_size: float, clearance: float) -> None:
    if not (cell_size > 0 and math.isfinite(cell_size)):
        raise ValueError(f"cell_size must be a positive number of metres, got {cell_size}")
    if not 0 <= clearance < cell_size / 2:
        raise ValueError(f"clearance must be in [0, {cell_size / 2}) m for {cell_size} m cells, got {clearance}")


def build_fleet_spec(
    library: Library,
    n_robots: int,
    starts=None,
    *,
    cell_size: float = DEFAULT_CELL_SIZE,
    clearance: float = DEFAULT_CLEARANCE,
    shelf_height: float = DEFAULT_SHELF_HEIGHT,
    timestep: float = DEFAULT_TIMESTEP,
    friction: Friction = PIONEER_FRICTION,
    aspect: float = WIDTH / HEIGHT,
) -> mujoco.MjSpec:
    """The two-floor library with ``n_robots`` Pioneer 3-DX robots (module docstring).

    Args:
        starts: node of each robot (heading +x); default: parked off the floor.
        cell_size: cell edge, m (default `DEFAULT_CELL_SIZE`, 0.6 m; module docstring).
        clearance, shelf_height, timestep, friction: as in `scene.build_scene`.
        aspect: image width / height that the camera ``fleet_top`` is framed for.

    Returns:
        An uncompiled spec: geoms ``bay_<i>``, ``delivery_<i>``, ``channel_<floor>_<i>``, the
        floors' ``wall_f<floor>_*`` and ``shelf_f<floor>_*``, bodies ``robot<i>_chassis``, actuators
        ``robot<i>_left_wheel_vel`` / ``robot<i>_right_wheel_vel``, camera ``fleet_top``.
    """
    _check_cell_size(cell_size, clearance)
    if not (isinstance(n_robots, (int, np.integer)) and n_robots >= 1):
        raise ValueError(f"n_robots must be a positive integer, got {n_robots!r}")
    if not timestep > 0:
        raise ValueError(f"timestep must be positive, got {timestep}")
    if not isinstance(friction, Friction):
        raise ValueError(f"friction must be an energy.Friction, got {type(friction).__name__}")
    s = cell_size
    spec = mujoco.MjSpec()
    spec.modelname = f"{library.name} fleet of {n_robots}"
    set_scene_options(spec, timestep, offscreen=(1920, 1088))
    world = spec.worldbody

    x_max = library.rows * s
    y_max = floor_origin(library, library.n_floors - 1, s)[1] + library.cols * s
    cx, cy = x_max / 2, y_max / 2
    add_floor_material(spec, s)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[x_max + 2, y_max + 2, 0.05],
                   material="floor", contype=GROUND_BIT, conaffinity=0)
    world.add_light(pos=[cx, cy, 6.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    diffuse=[0.6, 0.6, 0.6], castshadow=False)

    for f in range(library.n_floors):
        grid = GridMap(obstacles=library.shelves[f], targets=(_first_free(library, f),), cell_size=s,
                       name=f"{library.name}_floor{f}")
        add_grid_obstacles(spec, grid, origin=floor_origin(library, f, s), clearance=clearance,
                           shelf_height=shelf_height, label=f"f{f}_")
    marker = dict(type=mujoco.mjtGeom.mjGEOM_CYLINDER, contype=0, conaffinity=0, group=1)
    for i, node in enumerate(library.bay_nodes):
        world.add_geom(name=f"bay_{i}", pos=[*node_xy(library, node, s), 0.002], size=[0.4 * s, 0.002, 0],
                       rgba=list(BAY_WAITING_RGBA), **marker)
    for i, node in enumerate(library.delivery_nodes):
        world.add_geom(name=f"delivery_{i}", pos=[*node_xy(library, node, s), 0.002], size=[0.4 * s, 0.002, 0],
                       rgba=list(DELIVERY_RGBA), **marker)
    for i, pair in enumerate(library.channel_nodes):
        for f, node in enumerate(pair):
            world.add_geom(name=f"channel_{f}_{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                           pos=[*node_xy(library, node, s), 0.002], size=[0.45 * s, 0.45 * s, 0.002],
                           rgba=list(CHANNEL_RGBA), contype=0, conaffinity=0, group=1)

    # Looking straight down, image right = +y, image up = -x: the map text as written; high
    # enough that the walls' top edges (nearer the camera than the floor) are in the frame.
    fovy = 45.0
    margin = clearance + WALL_THICKNESS + 0.1
    half_w, half_h = y_max / 2 + margin, x_max / 2 + margin
    height = max(half_h, half_w / aspect) / math.tan(math.radians(fovy / 2)) + shelf_height
    world.add_camera(name="fleet_top", pos=[cx, cy, height], quat=_xyaxes_quat([0, 1, 0], [-1, 0, 0]), fovy=fovy)

    for i in range(n_robots):
        robot = load_robot_spec(friction)
        robot.material("body_red").rgba = list(robot_colour(i))
        chassis = robot.geom("chassis_collision")
        chassis.contype = CHASSIS_BIT
        chassis.conaffinity = OBSTACLE_BIT | CHASSIS_BIT
        if starts is None:
            x, y = PARK_X, -2.0 * i
        else:
            x, y = node_xy(library, int(starts[i]), s)
        frame = world.add_frame(pos=[x, y, 0.0], quat=_yaw_quat(0.0))
        spec.attach(robot, prefix=f"robot{i}_", frame=frame)
    return spec


def _first_free(library: Library, floor: int) -> tuple[int, int]:
    """A navigable cell of ``floor`` (GridMap needs one target; the fleet scene draws none)."""
    r, c = np.argwhere(~library.shelves[floor])[0]
    return int(r), int(c)


@dataclass(frozen=True, eq=False)
class FleetScene:
    """A compiled fleet scene and the indices the executor needs.

    Attributes:
        model: the compiled model.
        cell_size: cell edge, m.
        qpos_adr, dof_adr: int (n,), each robot's free joint addresses in qpos and qvel.
        actuators: int (n, 2), each robot's left and right actuator ids.
        chassis_geom: int (n,), each robot's chassis collision geom id.
        robot_of_geom: int (ngeom,), the robot a geom belongs to, -1 for the world's.
        is_obstacle: bool (ngeom,), shelves and walls.
        bay_geom, delivery_geom: int, marker geom ids in bay / delivery point order.
    """

    model: mujoco.MjModel
    cell_size: float
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuators: np.ndarray
    chassis_geom: np.ndarray
    robot_of_geom: np.ndarray
    is_obstacle: np.ndarray
    bay_geom: np.ndarray
    delivery_geom: np.ndarray

    @property
    def n_robots(self) -> int:
        return int(self.qpos_adr.shape[0])


def compile_fleet_scene(library: Library, n_robots: int, starts=None, **kw) -> FleetScene:
    """`build_fleet_spec` compiled, with its indices; keyword arguments are `build_fleet_spec`'s."""
    model = build_fleet_spec(library, n_robots, starts, **kw).compile()
    return fleet_scene_of(
        model, n_robots, kw.get("cell_size", DEFAULT_CELL_SIZE),
        bay_geom=[model.geom(f"bay_{i}").id for i in range(len(library.bay_nodes))],
        delivery_geom=[model.geom(f"delivery_{i}").id for i in range(len(library.delivery_nodes))])


def fleet_scene_of(model: mujoco.MjModel, n_robots: int, cell_size: float, bay_geom=(), delivery_geom=()) -> FleetScene:
    """The `FleetScene` of a compiled model whose robots were attached as ``robot<i>_`` (any map:
    the warehouse window's scene uses it too); ``bay_geom``, ``delivery_geom``: marker geom ids."""
    bodies = [model.body(f"robot{i}_chassis").id for i in range(n_robots)]
    joints = [model.body_jntadr[b] for b in bodies]
    robot_of_body = np.full(model.nbody, -1, dtype=np.int64)
    for b in range(1, model.nbody):
        root = b
        while model.body_parentid[root] != 0:
            root = model.body_parentid[root]
        if root in bodies:
            robot_of_body[b] = bodies.index(root)
    names = [model.geom(g).name for g in range(model.ngeom)]
    return FleetScene(
        model=model,
        cell_size=float(cell_size),
        qpos_adr=np.array([model.jnt_qposadr[j] for j in joints], dtype=np.int64),
        dof_adr=np.array([model.jnt_dofadr[j] for j in joints], dtype=np.int64),
        actuators=np.array([[model.actuator(f"robot{i}_{side}_wheel_vel").id for side in ("left", "right")]
                            for i in range(n_robots)], dtype=np.int64),
        chassis_geom=np.array([model.geom(f"robot{i}_chassis_collision").id for i in range(n_robots)], dtype=np.int64),
        robot_of_geom=robot_of_body[model.geom_bodyid],
        is_obstacle=np.array([n.startswith(("shelf_", "wall_")) for n in names], dtype=bool),
        bay_geom=np.array(bay_geom, dtype=np.int64),
        delivery_geom=np.array(delivery_geom, dtype=np.int64),
    )


# --- execution --------------------------------------------------------------------------------


def _yaw_of(q: np.ndarray) -> float:
    qw, qx, qy, qz = q
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _start_yaws(library: Library, positions: np.ndarray, cell_size: float) -> np.ndarray:
    """Each robot's start heading: along its first move on its floor (0, i.e. +x, if none)."""
    n = positions.shape[1]
    out = np.zeros(n)
    for i in range(n):
        moves = np.flatnonzero(positions[1:, i] != positions[:-1, i])
        for k in moves:
            a, b = int(positions[k, i]), int(positions[k + 1, i])
            if a >= 0 and b >= 0 and library.cell(a)[0] == library.cell(b)[0]:  # -1: in a lift car
                (xa, ya), (xb, yb) = node_xy(library, a, cell_size), node_xy(library, b, cell_size)
                out[i] = math.atan2(yb - ya, xb - xa)
                break
    return out


class _Fleet:
    """Poses, drive loops, commands and per-robot accounting of one `simulate_fleet` run."""

    def __init__(self, scene: FleetScene, drive_train: DriveTrain, drive_loop: DriveLoop, control_dt: float,
                 nsub: int):
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        self.drive_train = drive_train
        self.nsub = nsub
        n = scene.n_robots
        # One drive loop per robot; their pose noise (if any) from independent seeded streams.
        seeds = np.random.SeedSequence(drive_loop.seed).generate_state(n)
        self.loops = [DriveLoopState(replace(drive_loop, seed=int(seeds[i])), control_dt, nsub) for i in range(n)]
        self.wheels = scene.actuators.reshape(-1)
        self.wheel_dofs = scene.model.jnt_dofadr[scene.model.actuator_trnid[self.wheels, 0]]
        self.damping, self.force_range = servo_damping(scene.model, self.wheels)
        self.mechanical = np.zeros(n)
        self.motor = np.zeros(n)
        self.on_time = np.zeros(n)  # time each robot was on the floor (or in an elevator), s
        self.distance = np.zeros(n)
        self.robot_pairs: dict[tuple[int, int], int] = {}
        self.obstacle_contacts = 0
        self._touching: set = set()
        self.warnings0 = self.data.warning.number.copy()

    def pose(self, i: int) -> tuple[float, float, float]:
        a = self.scene.qpos_adr[i]
        q = self.data.qpos
        return float(q[a]), float(q[a + 1]), _yaw_of(q[a + 3 : a + 7])

    def at_rest(self, i: int) -> bool:
        """Robot i's drive loop holds no command and both wheels turn slower than REST_SPEED."""
        v = self.scene.dof_adr[i] + 6
        return self.loops[i].idle and abs(self.data.qvel[v]) < REST_SPEED and abs(self.data.qvel[v + 1]) < REST_SPEED

    def place(self, i: int, x: float, y: float, yaw: float) -> None:
        """Put robot i at (x, y) m, heading ``yaw`` rad, at rest (an elevator or the start)."""
        a, v = self.scene.qpos_adr[i], self.scene.dof_adr[i]
        self.data.qpos[a : a + 3] = [x, y, 0.0]
        self.data.qpos[a + 3 : a + 7] = _yaw_quat(yaw)
        self.data.qvel[v : v + 8] = 0.0  # free joint and both wheels
        self.data.ctrl[self.scene.actuators[i]] = 0.0

    def park(self, i: int) -> None:
        self.place(i, PARK_X, -2.0 * i, 0.0)

    def advance(self, commands: dict[int, list[tuple[float, float]]], on_floor: np.ndarray) -> None:
        """One control period: each robot's drive-loop wheel commands (one pair for the period,
        or one per physics step), ``nsub`` physics steps; energy per wheel through
        `energy.wheel_power` (mechanical power clipped per wheel; battery power of the drivers)."""
        model, data, nsub, acts = self.model, self.data, self.nsub, self.scene.actuators
        ramps = []
        for i, cmds in commands.items():
            if len(cmds) == 1:
                data.ctrl[acts[i]] = cmds[0]
            else:
                ramps.append((acts[i], cmds))
        force = np.empty((nsub, self.wheels.size))
        before, after = np.empty_like(force), np.empty_like(force)
        for j in range(nsub):
            for act, cmds in ramps:
                data.ctrl[act] = cmds[j]
            mujoco.mj_step(model, data)
            force[j] = data.actuator_force[self.wheels]  # reported at the start of the step
            before[j] = data.actuator_velocity[self.wheels]
            after[j] = data.qvel[self.wheel_dofs]
        torque = applied_torque(force, before, after, self.damping, self.force_range)
        mech, battery = wheel_power(torque, after, self.drive_train)
        dt = model.opt.timestep
        self.mechanical += (np.maximum(mech, 0.0).sum(axis=0) * dt).reshape(-1, 2).sum(axis=1)
        self.motor += (battery.sum(axis=0) * dt).reshape(-1, 2).sum(axis=1)
        self.on_time[on_floor] += nsub * dt

    def battery(self) -> np.ndarray:
        """Battery energy per robot, J: motor drivers plus the electronics while on the floor."""
        return self.motor + self.drive_train.electronics_power * self.on_time

    def count_contacts(self) -> None:
        """Contact events since the last call: robot pairs and robot-shelf pairs newly touching."""
        data, scene = self.data, self.scene
        now: set = set()
        if data.ncon:
            g = data.contact.geom[: data.ncon]
            r = scene.robot_of_geom[g]
            both = (r[:, 0] >= 0) & (r[:, 1] >= 0) & (r[:, 0] != r[:, 1])
            for a, b in r[both]:
                now.add((min(a, b), max(a, b)))
            hit = ((r[:, 0] >= 0) & scene.is_obstacle[g[:, 1]]) | ((r[:, 1] >= 0) & scene.is_obstacle[g[:, 0]])
            for (g1, g2), (r1, r2) in zip(g[hit], r[hit]):
                now.add(("shelf", int(max(r1, r2)), int(g1 if scene.is_obstacle[g1] else g2)))
        for key in now - self._touching:
            if key[0] == "shelf":
                self.obstacle_contacts += 1
            else:
                pair = (int(key[0]), int(key[1]))
                self.robot_pairs[pair] = self.robot_pairs.get(pair, 0) + 1
        self._touching = now

    def warnings(self) -> dict[str, int]:
        diff = self.data.warning.number - self.warnings0
        return {mujoco.mjtWarning(k).name: int(c) for k, c in enumerate(diff) if c}


def simulate_fleet(
    library: Library,
    run: FleetRun,
    *,
    cell_size: float = DEFAULT_CELL_SIZE,
    clearance: float = DEFAULT_CLEARANCE,
    timestep: float = DEFAULT_TIMESTEP,
    control_hz: float = CONTROL_HZ,
    friction: Friction = PIONEER_FRICTION,
    drive_train: DriveTrain = PIONEER_DRIVE_TRAIN,
    drive_loop: DriveLoop = PIONEER_DRIVE_LOOP,
    seed: int = 0,
    start_noise: float = 0.0,
    record: bool = False,
) -> dict:
    """Drive a fleet run's grid moves in MuJoCo (module docstring) and measure it.

    Args:
        library: the map the run was made on.
        run: a `executor.FleetRun` (positions and stages); a failed run is not driven: it is
            reported as a failure ``"plan failed: <run.failure>"`` with NaN metrics.
        cell_size: cell edge, m (default `DEFAULT_CELL_SIZE`, 0.6 m; module docstring).
        clearance, timestep: as in `scene.build_scene`.
        control_hz: control rate, Hz.
        friction, drive_train, drive_loop: as in `simulate.simulate` (`energy.Friction`,
            `energy.DriveTrain`, `drive.DriveLoop`); each robot has its own drive loop, robot i's
            pose noise (if any) seeded from ``SeedSequence(drive_loop.seed)``'s i-th state.
        seed, start_noise: each robot starts ``start_noise`` m (standard deviation, per axis) off
            its cell centre and ``start_noise / LOOKAHEAD`` rad off its heading, drawn from
            ``numpy.random.default_rng(seed)``; with the default 0 the seed does nothing.
        record: also return the trajectory (for `render_fleet_video`).

    Returns:
        A dict: ``success`` (every grid step done, no MuJoCo warning, no robot-robot and no
        robot-shelf contact), ``completed`` (every grid step done), ``failure`` ("" or why),
        ``time_s`` (simulated), ``grid_steps``, ``n_robots``, ``cell_size_m``,
        ``robot_contacts`` (events, all pairs), ``robot_contact_pairs`` ([i, j, events] lists),
        ``obstacle_contacts``, ``warnings`` ({name: count}), per robot lists ``distance_m``,
        ``mechanical_energy_j``, ``motor_energy_j``, ``battery_energy_j`` (motors plus
        electronics while the robot is on the floor or in an elevator) and ``on_time_s`` (NaN,
        like ``time_s``, after a MuJoCo warning or a NaN state), ``wall_s``; with ``record``,
        ``trajectory``: ``t`` (s), ``qpos`` (one row per control period), ``step_times`` (start
        of each grid step and the end, s).
    """
    if not isinstance(run, FleetRun):
        raise ValueError(f"run must be an executor.FleetRun, got {type(run).__name__}")
    if run.stages is None:
        raise ValueError("run.stages is missing: score the run with executor.run_from_positions first")
    if not control_hz > 0:
        raise ValueError(f"control_hz must be positive, got {control_hz}")
    if not start_noise >= 0:
        raise ValueError(f"start_noise must be >= 0 m, got {start_noise}")
    if not isinstance(drive_train, DriveTrain):
        raise ValueError(f"drive_train must be an energy.DriveTrain, got {type(drive_train).__name__}")
    if not isinstance(drive_loop, DriveLoop):
        raise ValueError(f"drive_loop must be a drive.DriveLoop, got {type(drive_loop).__name__}")
    n = run.n_robots
    if not run.success:
        nan = [float("nan")] * n
        return dict(success=False, completed=False, failure=f"plan failed: {run.failure}", time_s=float("nan"),
                    grid_steps=run.makespan, n_robots=n, cell_size_m=cell_size, robot_contacts=0,
                    robot_contact_pairs=[], obstacle_contacts=0, warnings={}, distance_m=nan,
                    mechanical_energy_j=nan, motor_energy_j=nan, battery_energy_j=nan, on_time_s=nan, wall_s=0.0)
    t_wall = time.perf_counter()
    scene = compile_fleet_scene(library, n, run.positions[0], cell_size=cell_size, clearance=clearance,
                                timestep=timestep, friction=friction)
    nsub = max(1, int(round(1.0 / (control_hz * scene.model.opt.timestep))))
    fleet = _Fleet(scene, drive_train, drive_loop, nsub * scene.model.opt.timestep, nsub)
    rng = np.random.default_rng(seed)
    yaws = _start_yaws(library, run.positions, cell_size)
    for i in range(n):
        x, y = node_xy(library, int(run.positions[0, i]), cell_size)
        dx, dy, dyaw = rng.normal(0.0, 1.0, 3) * start_noise if start_noise > 0 else (0.0, 0.0, 0.0)
        fleet.place(i, x + dx, y + dy, yaws[i] + dyaw / LOOKAHEAD)
    mujoco.mj_forward(scene.model, fleet.data)
    failure, trajectory = _drive(library, run, fleet, record)
    completed = not failure
    per_robot = dict(distance_m=fleet.distance, mechanical_energy_j=fleet.mechanical, motor_energy_j=fleet.motor,
                     battery_energy_j=fleet.battery(), on_time_s=fleet.on_time)
    sim_time = float(fleet.data.time)
    if "MuJoCo warning" in failure or "NaN" in failure:  # the state was reset or broke: no metrics
        per_robot = {k: np.full(n, np.nan) for k in per_robot}
        sim_time = float("nan")
    warnings = fleet.warnings()
    robot_contacts = sum(fleet.robot_pairs.values())
    if completed and warnings:
        failure = "MuJoCo warning: " + ", ".join(warnings)
    elif completed and robot_contacts:
        failure = f"{robot_contacts} robot-robot contact events"
    elif completed and fleet.obstacle_contacts:
        failure = f"{fleet.obstacle_contacts} robot-shelf contact events"
    out = dict(
        success=not failure,
        completed=completed,
        failure=failure,
        time_s=sim_time,
        grid_steps=run.makespan,
        n_robots=n,
        cell_size_m=float(cell_size),
        robot_contacts=int(robot_contacts),
        robot_contact_pairs=[[a, b, c] for (a, b), c in sorted(fleet.robot_pairs.items())],
        obstacle_contacts=int(fleet.obstacle_contacts),
        warnings=warnings,
        **{k: v.tolist() for k, v in per_robot.items()},
        wall_s=time.perf_counter() - t_wall,
    )
    if record:
        out["trajectory"] = trajectory
    return out


def _drive(library: Library, run: FleetRun, fleet: _Fleet, record: bool):
    """Execute the grid steps in lockstep; returns (failure or "", trajectory dict or None)."""
    scene, data = fleet.scene, fleet.data
    s, d = scene.cell_size, LOOKAHEAD
    positions, stages = run.positions, run.stages
    n = run.n_robots
    step_limit = STEP_TIME_FACTOR * (s / SPEED + math.pi * LOOKAHEAD / SPEED) + STEP_TIME_MARGIN
    controllers = [VectorFieldController() for _ in range(n)]
    on_floor = np.ones(n, dtype=bool)
    car_yaw: dict[int, float] = {}  # lifts as resources: the heading of each robot in a car
    times, qpos, step_times = [0.0], [data.qpos.copy()] if record else [], []

    def stop(reason: str):
        return reason, _trajectory(times, qpos, step_times, data, record)

    for k in range(positions.shape[0] - 1):
        step_times.append(float(data.time))
        movers, riders = [], []
        for i in range(n):
            if not on_floor[i]:
                continue
            if stages[k, i] == DONE:  # finished at time k: leaves the floor
                fleet.park(i)
                on_floor[i] = False
                continue
            a, b = int(positions[k, i]), int(positions[k + 1, i])
            if a == b:
                continue
            if b < 0:  # boards a lift car (`lifts`, node -1 while inside): parked, a timed hold
                car_yaw[i] = fleet.pose(i)[2]
                fleet.park(i)
                continue
            if a < 0:  # leaves the car: on its landing at the end of the step, as an elevator rider
                riders.append((i, *node_xy(library, b, s), car_yaw.pop(i, 0.0)))
                continue
            (xa, ya), (xb, yb) = node_xy(library, a, s), node_xy(library, b, s)
            if library.cell(a)[0] != library.cell(b)[0]:  # an elevator ride
                riders.append((i, xb, yb, fleet.pose(i)[2]))
                fleet.park(i)
                continue
            ux, uy = (xb - xa) / math.hypot(xb - xa, yb - ya), (yb - ya) / math.hypot(xb - xa, yb - ya)
            controllers[i].reset([[xa, ya], [xb + d * ux, yb + d * uy]])
            movers.append(i)
        gates = _follow_gates(positions[k], positions[k + 1], movers)
        gap = FOLLOW_GAP * s
        limit = step_limit * (1 + _longest_chain(gates))  # a follower waits for those ahead
        t0 = data.time
        in_car = bool((positions[k] < 0).any() or (positions[k + 1] < 0).any())  # lifts as resources: a timed hold
        least = ELEVATOR_CELLS * s / SPEED if riders or in_car else 0.0
        done_at: dict[int, float] = {}
        arrived: set[int] = set()
        while len(arrived) < len(movers) or data.time - t0 < least - 1e-9:
            if data.time - t0 > limit:
                late = next(i for i in movers if i not in arrived)
                return stop(f"grid step {k}: robot {late} did not reach node {int(positions[k + 1, late])} "
                            f"within {limit:.1f} s")
            for i in list(gates):
                leaver = gates[i]
                x, y, _ = fleet.pose(leaver)
                cx, cy = node_xy(library, int(positions[k, leaver]), s)
                if controllers[leaver].done or math.hypot(x - cx, y - cy) >= gap:
                    del gates[i]
            before = {i: fleet.pose(i) for i in movers}
            commands = {}
            for i in np.flatnonzero(on_floor):
                left = right = 0.0
                if i in before and i not in gates and not controllers[i].done:
                    left, right = controllers[i](*fleet.loops[i].observe(*before[i]))
                    if controllers[i].done:
                        done_at[i] = float(data.time)
                        left = right = 0.0
                commands[int(i)] = fleet.loops[i].command(left, right)
            fleet.advance(commands, on_floor)
            for i, (x0, y0, _) in before.items():
                x, y, _ = fleet.pose(i)
                fleet.distance[i] += math.hypot(x - x0, y - y0)
                if i in done_at and (fleet.at_rest(i) or data.time - done_at[i] >= SETTLE_LIMIT):
                    arrived.add(i)
            fleet.count_contacts()
            if record:
                times.append(float(data.time))
                qpos.append(data.qpos.copy())
            if not np.isfinite(data.qpos).all():
                return stop(f"grid step {k}: NaN or inf in the state")
            if fleet.warnings():
                return stop(f"grid step {k}: MuJoCo warning {', '.join(fleet.warnings())}")
        for i, x, y, yaw in riders:
            fleet.place(i, x, y, yaw)
        if riders:
            mujoco.mj_forward(scene.model, data)
            if record:  # the step's last sample shows the riders arrived
                qpos[-1] = data.qpos.copy()
    return "", _trajectory(times, qpos, step_times, data, record)


def _follow_gates(here: np.ndarray, there: np.ndarray, movers: list[int]) -> dict[int, int]:
    """{follower: leaver} for movers entering a cell that another mover leaves in this step,
    leaving out the robots of a cycle (each follows the next: no one could start)."""
    leaving = {int(here[j]): j for j in movers}
    gates = {i: leaving[int(there[i])] for i in movers if int(there[i]) in leaving}
    for start in list(gates):
        chain, i = [start], gates.get(start)
        while i is not None and i not in chain:
            chain.append(i)
            i = gates.get(i)
        if i == start:  # a cycle
            for j in chain:
                gates.pop(j, None)
    return gates


def _longest_chain(gates: dict[int, int]) -> int:
    """Length of the longest follower -> leaver -> ... chain (gates hold no cycles)."""
    longest = 0
    for i in gates:
        length = 0
        while i in gates:
            i, length = gates[i], length + 1
        longest = max(longest, length)
    return longest


def _trajectory(times, qpos, step_times, data, record):
    if not record:
        return None
    if not qpos or times[-1] != data.time:
        times.append(float(data.time))
        qpos.append(data.qpos.copy())
    return dict(t=np.array(times), qpos=np.array(qpos), step_times=np.array(step_times + [float(data.time)]))


# --- video ------------------------------------------------------------------------------------


def marker_colours(library: Library, run: FleetRun, scene: FleetScene) -> np.ndarray:
    """float32 (T + 1, ngeom, 4): the model's geom colours at each grid time, with the markers
    coloured as in the dissertation's video: a bay or delivery point that a robot is serving (the
    bay it is bound for, the delivery point of the book it carries) in that robot's colour; other
    bays red while a book is still to be picked up there, else green."""
    positions, stages, goals = run.positions, run.stages, run.goals
    n_t = positions.shape[0]
    base = scene.model.geom_rgba.astype(np.float32)
    out = np.repeat(base[None], n_t, axis=0)
    bay_index = {int(b): k for k, b in enumerate(library.bay_nodes)}
    dp_index = {int(p): k for k, p in enumerate(library.delivery_nodes)}
    # Pick-ups: the robot enters CARRY at time t standing on the bay.
    picked = np.zeros((n_t, len(bay_index)), dtype=np.int64)
    for t in range(n_t):
        for i in range(run.n_robots):
            if stages[t, i] == CARRY and (t == 0 or stages[t - 1, i] != CARRY):
                picked[t, bay_index[int(positions[t, i])]] += 1
    later = picked[::-1].cumsum(axis=0)[::-1] - picked  # pick-ups after time t, per bay
    waiting = np.where(later > 0, 1, 0)
    out[:, scene.bay_geom] = np.where(waiting[..., None] == 1, np.float32(BAY_WAITING_RGBA), np.float32(BAY_EMPTY_RGBA))
    for t in range(n_t):
        for i in range(run.n_robots):
            g = int(goals[t, i])
            if g < 0:
                continue
            if stages[t, i] == TO_BAY and g in bay_index:
                out[t, scene.bay_geom[bay_index[g]]] = robot_colour(i)
            elif stages[t, i] == CARRY and g in dp_index:
                out[t, scene.delivery_geom[dp_index[g]]] = robot_colour(i)
    return out


def books_delivered(run: FleetRun) -> np.ndarray:
    """int (T + 1, n_robots): the books each robot has delivered by each grid time. A robot
    delivers in the step at whose end it leaves stage CARRY (it stands on the book's delivery
    point; `tasks.QUEUE_RULE`)."""
    stages = run.stages
    done = (stages[:-1] == CARRY) & (stages[1:] != CARRY)
    return np.vstack([np.zeros((1, run.n_robots), dtype=np.int64), np.cumsum(done, axis=0)])


def fleet_caption(width: int, band: int, t: float, step: int, makespan: int, delivered: np.ndarray,
                  n_books: int, lifts: str = "") -> np.ndarray:
    """The fleet video's caption band (uint8, ``band`` x ``width`` x 3): the simulated time, the
    grid step, and the books each robot has delivered, each count beside a square of that
    robot's colour, then the total; with ``lifts`` (`lifts.lift_caption`, lifts as resources)
    that text on a second line."""
    from PIL import Image, ImageDraw

    image = Image.new("RGB", (width, band), (28, 28, 28))
    draw = ImageDraw.Draw(image)
    font = caption_font(band // 2 if lifts else band)
    white, mid = (255, 255, 255), band // 4 if lifts else band // 2
    if lifts:
        draw.text((8, band * 3 // 4), lifts, font=font, fill=white, anchor="lm")
        band = band // 2  # the squares of the first line
    text = f"t = {t:6.1f} s   step {step}/{makespan}   books delivered"
    draw.text((8, mid), text, font=font, fill=white, anchor="lm")
    x = 8 + draw.textlength(text, font=font) + band // 2
    side = band // 2
    for i, count in enumerate(delivered):
        rgb = tuple(int(255 * c) for c in robot_colour(i)[:3])
        draw.rectangle([x, mid - side // 2, x + side, mid + side // 2], fill=rgb, outline=white)
        x += side + 4
        draw.text((x, mid), str(int(count)), font=font, fill=white, anchor="lm")
        x += draw.textlength(str(int(count)), font=font) + band // 3
    draw.text((x + band // 3, mid), f"total {int(np.sum(delivered))}/{n_books}", font=font, fill=white, anchor="lm")
    return np.asarray(image)


def floor_labels(library: Library, renderer_scene, cell_size: float, width: int, height: int,
                 clearance: float = DEFAULT_CLEARANCE) -> list[tuple[str, float, float]]:
    """(name, column, row) of each floor's label (`FLOOR_NAMES`) in the ``fleet_top`` image:
    centred on the top of the floor's upper wall (row -1 side), where it covers no cell."""
    x = -(clearance + WALL_THICKNESS / 2)
    points = [[x, floor_origin(library, f, cell_size)[1] + library.cols * cell_size / 2, DEFAULT_SHELF_HEIGHT]
              for f in range(library.n_floors)]
    pix = project(renderer_scene, points, width, height)
    return [(FLOOR_NAMES[f], float(c), float(r)) for f, (c, r) in enumerate(pix)]


def render_fleet_video(
    library: Library,
    run: FleetRun,
    path: str | os.PathLike,
    *,
    cell_size: float = DEFAULT_CELL_SIZE,
    fps: float = FPS,
    speedup: float = SPEEDUP,
    width: int = WIDTH,
    height: int = HEIGHT,
    max_seconds: float | None = None,
    simulation: dict | None = None,
    lift_log: tuple | None = None,
) -> dict:
    """Simulate ``run`` (`simulate_fleet` with ``record=True``) and write a top-down MP4 of it,
    off-screen (EGL; `render.open_renderer`, `render.write_video`): each robot in its own colour
    (`ROBOT_COLOURS`), markers as in `marker_colours`, each floor named on its upper wall
    (`floor_labels`), and above the map a caption band (`fleet_caption`: time, grid step, books
    delivered per robot in the robot's colour, total).

    Args:
        path: the video file (written through a temporary file and a rename).
        fps, speedup: video frame rate, and simulated seconds per video second.
        width, height: frame size, pixels, caption band included; multiples of 16.
        max_seconds: render only the first this many simulated seconds (None: all).
        simulation: a `simulate_fleet(..., record=True)` result of this run to reuse.
        lift_log: `lifts.LiftRun.lift_log` of a run with lifts as resources: each lift's
            occupancy in the caption (`lifts.lift_caption`); None with teleporting lifts.

    Returns:
        The simulation's dict (with ``video`` = the path and ``frames`` = the frame count).
    """
    if width % 16 or height % 16:
        raise ValueError(f"frame size {width} x {height}: width and height must be multiples of 16")
    if not run.success:
        raise ValueError(f"run failed ({run.failure}): nothing to show")
    sim = simulation if simulation is not None else simulate_fleet(library, run, cell_size=cell_size, record=True)
    if "trajectory" not in sim:
        raise ValueError("simulation: pass a simulate_fleet(..., record=True) result")
    traj = sim["trajectory"]
    band = caption_band_height(height)
    view_h = height - band
    scene = compile_fleet_scene(library, run.n_robots, run.positions[0], cell_size=sim["cell_size_m"],
                                aspect=width / view_h)
    duration = float(traj["t"][-1]) if max_seconds is None else min(float(traj["t"][-1]), max_seconds)
    times = frame_times(duration, fps, speedup)
    rows = np.clip(np.searchsorted(traj["t"], times, side="right") - 1, 0, len(traj["t"]) - 1)
    steps = np.clip(np.searchsorted(traj["step_times"], times, side="right") - 1, 0, run.makespan)
    colours = marker_colours(library, run, scene)
    delivered = books_delivered(run)
    n_books = int(delivered[-1].sum())

    def frames():
        model = scene.model
        data = mujoco.MjData(model)
        labels = None
        with open_renderer(model, width, view_h) as renderer:
            for t, row, step in zip(times, rows, steps):
                data.qpos[:] = traj["qpos"][row]
                mujoco.mj_forward(model, data)
                model.geom_rgba[:] = colours[step]
                renderer.update_scene(data, camera="fleet_top")
                if labels is None:  # the camera is fixed
                    labels = floor_labels(library, renderer.scene, scene.cell_size, width, view_h)
                view = draw_overlay(renderer.render(), labels, None)
                occupancy = "" if lift_log is None else lift_caption(lift_log[step])
                yield np.vstack([fleet_caption(width, band, float(t), int(step), run.makespan, delivered[step], n_books,
                                               occupancy), view])

    write_video(frames(), path, fps=fps)
    return dict(sim, video=str(path), frames=int(len(times)))


def main(argv: list[str] | None = None) -> int:
    """``python -m qlmujoco.fleet.sim``: centrally planned task streams driven in MuJoCo."""

    from .centralized import METHODS, run_centralized
    from .layout import load_library
    from .tasks import evaluation_tasks

    from ..cli import OneLineParser

    parser = OneLineParser(prog="python -m qlmujoco.fleet.sim",
                                     description="Drive centrally planned fleet runs in MuJoCo.")
    parser.add_argument("--library", default="library_2floor", help="library file or shipped name")
    parser.add_argument("--robots", type=int, nargs="+", default=[3])
    parser.add_argument("--runs", type=int, default=1, help="task streams per fleet size (the first ones)")
    parser.add_argument("--books", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--method", default="cbs", choices=METHODS)
    parser.add_argument("--max-nodes", type=int, default=50, help="CBS expansions per event")
    parser.add_argument("--cell-size", type=float, nargs="+", default=[DEFAULT_CELL_SIZE], help="cell edge(s), m")
    parser.add_argument("--video", help="write a video of the first run here (.mp4)")
    args = parser.parse_args(argv)
    try:
        library = load_library(args.library)
    except ValueError as exc:  # MapError: missing, a folder, unreadable, malformed, over the memory budget
        parser.error(f"--library: {exc}")
    print(f"{'robots':>6} {'run':>3} {'cell m':>6} {'ok':>3} {'steps':>5} {'sim s':>7} {'contacts':>8} {'shelf':>5} "
          f"{'mech J':>7} {'batt. J':>8} {'wall s':>6}  failure   (energies: fleet totals)")
    for n in args.robots:
        for k, task in enumerate(evaluation_tasks(library, n, args.runs, args.books, args.seed)):
            run = run_centralized(library, task, n, args.method, budget_s=None, max_nodes=args.max_nodes)
            for cell in args.cell_size:
                if args.video and k == 0 and n == args.robots[0] and cell == args.cell_size[0]:
                    out = render_fleet_video(library, run, args.video, cell_size=cell)
                else:
                    out = simulate_fleet(library, run, cell_size=cell)
                print(f"{n:6d} {k:3d} {cell:6.3f} {'yes' if out['success'] else 'no':>3} {out['grid_steps']:5d} "
                      f"{out['time_s']:7.1f} {out['robot_contacts']:8d} {out['obstacle_contacts']:5d} "
                      f"{np.sum(out['mechanical_energy_j']):7.1f} {np.sum(out['battery_energy_j']):8.1f} "
                      f"{out['wall_s']:6.1f}  {out['failure']}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
