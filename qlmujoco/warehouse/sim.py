"""A window of a lifelong warehouse run in MuJoCo: Pioneers driven through an action dependency graph.

Scene (`build_window_spec`). The problem's grid (League cell index ``row * width + col``), rows along
+x and columns along +y as in `qlmujoco.scene`, cells of `qlmujoco.fleet.sim.DEFAULT_CELL_SIZE`
(0.6 m: the smallest round size above twice the Pioneer's 0.2725 m sweep radius, so that two robots
on neighbouring cell centres can both turn in place; the fleet module's docstring gives the
measurement behind it). Shelves and walls from `scene.add_grid_obstacles`; one Pioneer 3-DX per
robot, attached as ``robot<i>_`` in its chassis colour (`fleet.sim.robot_colour`), its chassis
colliding with the other robots' and with shelves (`fleet.sim.CHASSIS_BIT`), so robot-robot
contacts are real contacts; one flat disc per robot (no collision) marks its current goal.

Execution (`simulate_window`). The grid plan (each robot's node at each step, grid4 moves) becomes
an action dependency graph (`qlmujoco.warehouse.adg`, Hoenig et al. 2019): each robot starts its
next move as soon as the moves it depends on are done, not at the plan's time. A move is driven as
in `qlmujoco.fleet.sim`: the robot's own `control.VectorFieldController` from its cell centre to
the next (turning in place first if it must; the control point aims `control.LOOKAHEAD` beyond the
next centre so that the axle stops on it), its wheel commands through its own `drive.DriveLoop`
(the firmware's acceleration limits and latency); the move is done once the controller is done
and the robot has come to rest. ``schedule="clock"`` drives the same moves by the plan's clock
instead (move of step k starts at ``k * step_s`` or when the robot is free): the executor without
the graph, for comparison.

Delay against the plan. A plan step lasts `step_seconds`: the time one robot alone needs in this
model to drive one cell straight from rest to rest (measured once per cell size and speed). A
robot's delay is the time its last move ends, in plan steps, minus the plan step at which it ends
in the plan; the fleet's ``delay_steps`` is the last move's end over the fleet in plan steps minus
the plan's steps. Turns, waits for other robots and slowed robots make it positive; a robot may also
run ahead of the plan (its waits are dropped), so a single robot's delay can be negative.

Measured: robot-robot and robot-shelf contact events (`fleet.sim._Fleet.count_contacts`: a pair
newly touching in a control period), the smallest distance between two robots' axle centres, the
time robots stood ready but blocked by the graph (``adg_wait_s``), MuJoCo's warnings, energies.
"""

from __future__ import annotations

import functools
import math
import os
import time

import mujoco
import numpy as np

from ..control import LOOKAHEAD, SPEED, VectorFieldController
from ..drive import PIONEER_DRIVE_LOOP, DriveLoop
from ..energy import PIONEER_DRIVE_TRAIN, PIONEER_FRICTION, DriveTrain, Friction
from ..fleet.sim import (CHASSIS_BIT, CONTROL_HZ, DEFAULT_CELL_SIZE, STEP_TIME_FACTOR, STEP_TIME_MARGIN, FleetScene,
                         _check_cell_size, _Fleet, fleet_scene_of, robot_colour)
from ..grid import GridMap
from ..scene import (DEFAULT_CLEARANCE, DEFAULT_SHELF_HEIGHT, DEFAULT_TIMESTEP, GROUND_BIT, OBSTACLE_BIT,
                     WALL_THICKNESS, _xyaxes_quat, _yaw_quat, add_floor_material, add_grid_obstacles, load_robot_spec,
                     set_scene_options)
from ..simulate import SETTLE_LIMIT
from .adg import ADG, ADGState, build_adg

SCHEDULES = ("adg", "clock")
WIDTH, HEIGHT = 960, 608
"""Default video frame size, pixels (multiples of 16), caption band included."""
VIDEO_FPS, VIDEO_SPEEDUP = 10.0, 30.0
"""The window's video is a time-lapse: 10 frames per second, 30 simulated seconds per video second
(one frame per 3 s; software rendering of 20 robots costs about a tenth of a second a frame)."""


def node_xy(node: int, width: int, cell_size: float) -> tuple[float, float]:
    """World (x, y) of the centre of grid node ``node`` (row-major, ``width`` columns), m."""
    r, c = divmod(int(node), int(width))
    return cell_size * (r + 0.5), cell_size * (c + 0.5)


def start_yaws(positions: np.ndarray, width: int) -> np.ndarray:
    """Each robot's start heading, rad: along its first move (0, i.e. +x, if it never moves)."""
    out = np.zeros(positions.shape[1])
    for i in range(positions.shape[1]):
        k = np.flatnonzero(positions[1:, i] != positions[:-1, i])
        if k.size:
            (ra, ca), (rb, cb) = divmod(int(positions[k[0], i]), width), divmod(int(positions[k[0] + 1, i]), width)
            out[i] = math.atan2(cb - ca, rb - ra)
    return out


def build_window_spec(free: np.ndarray, starts, yaws=None, *, cell_size: float = DEFAULT_CELL_SIZE,
                      clearance: float = DEFAULT_CLEARANCE, shelf_height: float = DEFAULT_SHELF_HEIGHT,
                      timestep: float = DEFAULT_TIMESTEP, friction: Friction = PIONEER_FRICTION,
                      aspect: float = WIDTH / HEIGHT) -> mujoco.MjSpec:
    """The warehouse grid ``free`` (bool (H, W)) with one Pioneer 3-DX on each start node (module
    docstring); ``yaws`` rad (default 0). Geoms ``goal_<i>`` (markers), camera ``window_top``."""
    _check_cell_size(cell_size, clearance)
    free = np.asarray(free, dtype=bool)
    starts = [int(s) for s in starts]
    h, w = free.shape
    s = cell_size
    spec = mujoco.MjSpec()
    spec.modelname = f"warehouse window of {len(starts)}"
    set_scene_options(spec, timestep, offscreen=(1920, 1088))
    world = spec.worldbody
    x_max, y_max = h * s, w * s
    add_floor_material(spec, s)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[x_max + 2, y_max + 2, 0.05],
                   material="floor", contype=GROUND_BIT, conaffinity=0)
    world.add_light(pos=[x_max / 2, y_max / 2, 8.0], dir=[0, 0, -1], type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                    diffuse=[0.6, 0.6, 0.6], castshadow=False)
    first = tuple(int(v) for v in np.argwhere(free)[0])
    add_grid_obstacles(spec, GridMap(obstacles=~free, targets=(first,), cell_size=s, name="warehouse"),
                       clearance=clearance, shelf_height=shelf_height)
    yaws = np.zeros(len(starts)) if yaws is None else yaws
    for i, node in enumerate(starts):
        world.add_geom(name=f"goal_{i}", type=mujoco.mjtGeom.mjGEOM_CYLINDER, pos=[*node_xy(node, w, s), 0.002],
                       size=[0.3 * s, 0.002, 0], rgba=list(robot_colour(i)), contype=0, conaffinity=0, group=1)
        robot = load_robot_spec(friction)
        robot.material("body_red").rgba = list(robot_colour(i))
        chassis = robot.geom("chassis_collision")
        chassis.contype = CHASSIS_BIT
        chassis.conaffinity = OBSTACLE_BIT | CHASSIS_BIT
        frame = world.add_frame(pos=[*node_xy(node, w, s), 0.0], quat=_yaw_quat(float(yaws[i])))
        spec.attach(robot, prefix=f"robot{i}_", frame=frame)
    fovy, margin = 45.0, clearance + WALL_THICKNESS + 0.1
    half_w, half_h = y_max / 2 + margin, x_max / 2 + margin
    height = max(half_h, half_w / aspect) / math.tan(math.radians(fovy / 2)) + shelf_height
    world.add_camera(name="window_top", pos=[x_max / 2, y_max / 2, height],
                     quat=_xyaxes_quat([0, 1, 0], [-1, 0, 0]), fovy=fovy)
    return spec


def compile_window_scene(free, starts, yaws=None, **kw) -> tuple[FleetScene, np.ndarray]:
    """`build_window_spec` compiled: its `fleet.sim.FleetScene` and the goal markers' geom ids."""
    model = build_window_spec(free, starts, yaws, **kw).compile()
    n = len(list(starts))
    goals = np.array([model.geom(f"goal_{i}").id for i in range(n)], dtype=np.int64)
    return fleet_scene_of(model, n, kw.get("cell_size", DEFAULT_CELL_SIZE)), goals


@functools.lru_cache(maxsize=8)
def step_seconds(cell_size: float = DEFAULT_CELL_SIZE, speed: float = SPEED, timestep: float = DEFAULT_TIMESTEP) -> float:
    """Seconds one plan step lasts: one robot alone driving one cell straight, from rest to rest
    (a 1 x 3 corridor, the same controller, drive loop and done rule as `simulate_window`)."""
    free = np.ones((1, 3), dtype=bool)
    out = simulate_window(free, np.array([[0], [1]]), cell_size=cell_size, timestep=timestep,
                          speed_factors=[speed / SPEED], step_s=1.0)
    if not out["completed"]:
        raise RuntimeError(f"the one-cell calibration drive failed: {out['failure']}")
    return float(out["time_s"])


def _move_path(move, width: int, s: float) -> list[list[float]]:
    """The controller's waypoints of a move: from the cell centre to `LOOKAHEAD` beyond the next."""
    (xa, ya), (xb, yb) = node_xy(move[0], width, s), node_xy(move[1], width, s)
    ux, uy = (xb - xa) / s, (yb - ya) / s
    return [[xa, ya], [xb + LOOKAHEAD * ux, yb + LOOKAHEAD * uy]]


def simulate_window(free, positions, *, schedule: str = "adg", cell_size: float = DEFAULT_CELL_SIZE,
                    clearance: float = DEFAULT_CLEARANCE, timestep: float = DEFAULT_TIMESTEP,
                    speed_factors=None, step_s: float | None = None, friction: Friction = PIONEER_FRICTION,
                    drive_train: DriveTrain = PIONEER_DRIVE_TRAIN, drive_loop: DriveLoop = PIONEER_DRIVE_LOOP,
                    record_dt: float | None = None) -> dict:
    """Drive a grid plan in MuJoCo (module docstring) and measure it.

    Args:
        free: bool (H, W), the grid.
        positions: int (T + 1, n), each robot's node at each plan time (a valid grid4 plan).
        schedule: "adg" (the action dependency graph) or "clock" (the plan's clock, no graph).
        cell_size: cell edge, m.
        speed_factors: per robot, its cruise speed over `control.SPEED` (default all 1: a robot
            slowed by 0.5 drives at half speed).
        step_s: seconds per plan step (default `step_seconds` of this cell size).
        record_dt: keep the state every this many simulated seconds (None: not kept).

    Returns:
        A dict: ``completed`` (every move done), ``success`` (completed, no contact, no warning),
        ``failure``, ``time_s`` (the last move's end), ``step_s``, ``plan_steps``, ``moves``,
        ``type2_edges``, ``delay_steps`` (fleet), ``delay_steps_per_robot`` (both NaN when not
        completed), ``adg_wait_s`` (per robot), ``robot_contacts``, ``robot_contact_pairs``, ``obstacle_contacts``,
        ``min_robot_gap_m`` (closest axle centres of two robots), ``warnings``,
        ``battery_energy_j`` (fleet), ``wall_s``; with ``record_dt``, ``trajectory``: ``t``,
        ``qpos``, ``done`` (moves each robot had finished) per sample.
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    free = np.asarray(free, dtype=bool)
    positions = np.asarray(positions, dtype=np.int64)
    n, width = positions.shape[1], free.shape[1]
    factors = np.ones(n) if speed_factors is None else np.asarray(speed_factors, dtype=float)
    if factors.shape != (n,) or not np.all(factors > 0):
        raise ValueError(f"speed_factors must be {n} positive numbers, got {speed_factors!r}")
    step_s = step_seconds(cell_size, timestep=timestep) if step_s is None else float(step_s)
    t_wall = time.perf_counter()
    adg = build_adg(positions)
    scene, _ = compile_window_scene(free, positions[0], start_yaws(positions, width), cell_size=cell_size,
                                    clearance=clearance, timestep=timestep, friction=friction)
    nsub = max(1, int(round(1.0 / (CONTROL_HZ * scene.model.opt.timestep))))
    fleet = _Fleet(scene, drive_train, drive_loop, nsub * scene.model.opt.timestep, nsub)
    mujoco.mj_forward(scene.model, fleet.data)
    run = _drive(adg, fleet, factors, schedule, step_s, width, record_dt)
    ends = run["ends"]
    plan_end = np.array([m[-1, 2] + 1 if m.shape[0] else 0 for m in adg.moves], dtype=float)
    last = np.array([e[-1] if e.size else 0.0 for e in ends])
    completed = not run["failure"]
    per_robot = last / step_s - plan_end if completed else np.full(n, np.nan)  # a run cut short has no delay
    warnings = fleet.warnings()
    contacts = int(sum(fleet.robot_pairs.values()))
    failure = run["failure"] or ("MuJoCo warning: " + ", ".join(warnings) if warnings else "") or (
        f"{contacts} robot-robot contact events" if contacts else "") or (
        f"{fleet.obstacle_contacts} robot-shelf contact events" if fleet.obstacle_contacts else "")
    out = dict(completed=completed, success=not failure, failure=failure, schedule=schedule,
               n_robots=n, cell_size_m=float(cell_size), step_s=step_s, plan_steps=adg.plan_steps,
               moves=adg.n_moves, type2_edges=len(adg.edges), following_cycles=len(adg.group_members),
               time_s=float(last.max()) if n else 0.0, sim_time_s=float(fleet.data.time),
               delay_steps=float(last.max() / step_s - adg.plan_steps) if n and completed else math.nan,
               delay_steps_per_robot=per_robot.tolist(), adg_wait_s=run["wait_s"].tolist(),
               robot_contacts=contacts, robot_contact_pairs=[[a, b, c] for (a, b), c in sorted(fleet.robot_pairs.items())],
               obstacle_contacts=int(fleet.obstacle_contacts), min_robot_gap_m=run["min_gap"], warnings=warnings,
               battery_energy_j=float(np.sum(fleet.battery())), wall_s=time.perf_counter() - t_wall)
    if record_dt is not None:
        out["trajectory"] = run["trajectory"]
    return out


class _Moves:
    """The moves under way in one `simulate_window` run: who drives which move since when, who
    waits, when each move ended (module docstring)."""

    def __init__(self, adg: ADG, fleet: _Fleet, factors, schedule: str, step_s: float, width: int):
        self.adg, self.fleet, self.schedule, self.step_s, self.width = adg, fleet, schedule, step_s, width
        s, n = fleet.scene.cell_size, adg.n_robots
        self.state = ADGState(adg)
        self.controllers = [VectorFieldController(speed=SPEED * f) for f in factors]
        self.limits = [STEP_TIME_FACTOR * (s / (SPEED * f) + math.pi * LOOKAHEAD / (SPEED * f)) + STEP_TIME_MARGIN
                       for f in factors]
        self.ends = [np.full(m.shape[0], np.nan) for m in adg.moves]
        self.began, self.done_at = np.zeros(n), np.full(n, np.nan)
        self.wait_s, self.min_gap = np.zeros(n), math.inf
        self.period = fleet.nsub * fleet.model.opt.timestep

    def start_ready(self) -> None:
        """Start every idle robot's next move that may start (the graph, or the plan's clock)."""
        state, t = self.state, self.fleet.data.time
        for i in range(self.adg.n_robots):
            if state.busy(i) or state.finished(i):
                continue
            a = int(state.done[i])
            if self.schedule == "adg":
                go = state.can_start(i)
            else:  # the plan's clock: the move of step k at k * step_s
                go = t + 1e-9 >= self.adg.moves[i][a, 2] * self.step_s
            if go:
                state.started[i] += 1
                self.controllers[i].reset(_move_path(self.adg.moves[i][a], self.width, self.fleet.scene.cell_size))
                self.began[i], self.done_at[i] = t, np.nan
            else:
                self.wait_s[i] += self.period

    def commands(self) -> dict:
        """Each robot's drive-loop commands for the next control period (idle robots: zero)."""
        fleet, out = self.fleet, {}
        for i in range(self.adg.n_robots):
            left = right = 0.0
            if self.state.busy(i) and not self.controllers[i].done:
                left, right = self.controllers[i](*fleet.loops[i].observe(*fleet.pose(i)))
                if self.controllers[i].done:
                    self.done_at[i], left, right = fleet.data.time, 0.0, 0.0
            out[i] = fleet.loops[i].command(left, right)
        return out

    def note_gap(self) -> None:
        """Keep the closest approach of two robots' axle centres."""
        n = self.adg.n_robots
        if n > 1:
            xy = np.array([self.fleet.pose(i)[:2] for i in range(n)])
            d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
            self.min_gap = min(self.min_gap, float(d[np.triu_indices(n, 1)].min()))

    def settle(self) -> str:
        """Finish the moves whose robot has arrived and come to rest; a failure line for a move
        past its time limit, else ""."""
        fleet, state, t = self.fleet, self.state, self.fleet.data.time
        for i in range(self.adg.n_robots):
            if not state.busy(i):
                continue
            a = int(state.done[i])
            if not math.isnan(self.done_at[i]) and (fleet.at_rest(i) or t - self.done_at[i] >= SETTLE_LIMIT):
                self.ends[i][a] = t
                state.finish(i)
            elif t - self.began[i] > self.limits[i]:
                step = int(self.adg.moves[i][a, 2])
                return f"robot {i}: move {a} (plan step {step}) not done within {self.limits[i]:.1f} s"
        return ""


def _drive(adg: ADG, fleet: _Fleet, factors, schedule: str, step_s: float, width: int, record_dt) -> dict:
    """Execute the moves (module docstring); returns failure, move end times, waits, the closest
    approach and the kept samples."""
    data, n = fleet.data, adg.n_robots
    moves = _Moves(adg, fleet, factors, schedule, step_s, width)
    samples: dict[str, list] = {"t": [], "qpos": [], "done": []}
    next_sample, failure = 0.0, ""

    def sample():
        samples["t"].append(float(data.time))
        samples["qpos"].append(data.qpos.copy())
        samples["done"].append(moves.state.done.copy())

    while not moves.state.finished():
        moves.start_ready()
        if schedule == "adg" and not any(moves.state.busy(i) for i in range(n)):
            failure = f"no robot can start at t = {data.time:.1f} s: the dependency graph has a cycle"
            break
        if record_dt is not None and data.time + 1e-9 >= next_sample:
            sample()
            next_sample += record_dt
        fleet.advance(moves.commands(), np.ones(n, dtype=bool))
        fleet.count_contacts()
        moves.note_gap()
        if not np.isfinite(data.qpos).all():
            failure = f"NaN or inf in the state at t = {data.time:.1f} s"
            break
        failure = moves.settle()
        if failure:
            break
    if record_dt is not None:
        sample()
    ends = [np.where(np.isnan(e), data.time, e) for e in moves.ends] if failure else moves.ends
    trajectory = {k: np.array(v) for k, v in samples.items()} if record_dt is not None else None
    return dict(failure=failure, ends=ends, wait_s=moves.wait_s, min_gap=moves.min_gap if n > 1 else math.nan,
                trajectory=trajectory)


# --- video ------------------------------------------------------------------------------------


def tasks_after_moves(positions, tasks_done) -> list[np.ndarray]:
    """Per robot, int (m_i + 1,): the tasks it has finished, by the plan, once it has done m of its
    moves (the plan's count at the last time before its next move: a task finished while it
    waits counts from its arrival)."""
    positions, tasks_done = np.asarray(positions), np.asarray(tasks_done)
    out = []
    for i in range(positions.shape[1]):
        moved = np.concatenate([[0], np.cumsum(positions[1:, i] != positions[:-1, i])])
        last = np.searchsorted(moved, np.arange(moved[-1] + 1), side="right") - 1
        out.append(tasks_done[last, i])
    return out


def goal_after_moves(positions, goals) -> list[np.ndarray]:
    """Per robot, int (m_i + 1,): its goal once it has done m moves (the goal of the step of its
    next move; after its last move, its goal in the plan's last step)."""
    adg_moves = build_adg(np.asarray(positions)).moves
    return [np.append(np.asarray(goals)[m[:, 2], i], np.asarray(goals)[-1, i]) for i, m in enumerate(adg_moves)]


def window_caption(title: str, t: float, finished: int, total: int, robots: int) -> str:
    """The single-robot videos' caption (`render._annotate`: title, time, count): simulated time,
    tasks finished of the window's, robots."""
    return f"{title}   t = {t:6.1f} s   tasks finished {finished}/{total}   {robots} robots"


def render_window_video(free, positions, sim: dict, path: str | os.PathLike, *, tasks_done, goals, title: str,
                        cell_size: float = DEFAULT_CELL_SIZE, fps: float = VIDEO_FPS, speedup: float = VIDEO_SPEEDUP,
                        width: int = WIDTH, height: int = HEIGHT) -> int:
    """Write a top-down MP4 of a `simulate_window` result kept with ``record_dt``, off-screen (EGL;
    `render.open_renderer`, `render.write_video`): each robot in its colour, its current goal a disc
    of that colour, a caption band above the map (`window_caption`). Returns the frame count."""
    from ..render import caption_band_height, draw_overlay, frame_times, open_renderer, write_video

    if width % 16 or height % 16:
        raise ValueError(f"frame size {width} x {height}: width and height must be multiples of 16")
    traj = sim.get("trajectory")
    if traj is None:
        raise ValueError("sim: pass a simulate_window(..., record_dt=...) result")
    positions = np.asarray(positions)
    n, w = positions.shape[1], np.asarray(free).shape[1]
    band = caption_band_height(height)
    scene, goal_geoms = compile_window_scene(free, positions[0], start_yaws(positions, w), cell_size=cell_size,
                                             aspect=width / (height - band))
    times = frame_times(float(traj["t"][-1]), fps, speedup)
    rows = np.clip(np.searchsorted(traj["t"], times, side="right") - 1, 0, len(traj["t"]) - 1)
    tasks, targets = tasks_after_moves(positions, tasks_done), goal_after_moves(positions, goals)
    total = int(np.asarray(tasks_done)[-1].sum())

    def frames():
        model, data = scene.model, mujoco.MjData(scene.model)
        with open_renderer(model, width, height - band) as renderer:
            for t, row in zip(times, rows):
                done = traj["done"][row]
                data.qpos[:] = traj["qpos"][row]
                for i in range(n):
                    model.geom_pos[goal_geoms[i], :2] = node_xy(int(targets[i][done[i]]), w, cell_size)
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera="window_top")
                finished = int(sum(tasks[i][done[i]] for i in range(n)))
                frame = np.vstack([np.full((band, width, 3), 28, dtype=np.uint8), renderer.render()])
                yield draw_overlay(frame, [], window_caption(title, float(t), finished, total, n))

    write_video(frames(), path, fps=fps)
    return int(len(times))
