"""Closed-loop MuJoCo runs of a `Path`: physics, a path-following controller, and the metrics.

`simulate` puts the Pioneer 3-DX at the path's start pose in the scene that `scene.compile_scene`
builds for the map, then alternates a control update (read the pose, call the controller, pass
its wheel speeds through the firmware drive loop, `drive.DriveLoop`: latency, acceleration ramps,
yaw cap, optional pose noise) with ``k`` physics steps, ``k = round(1 / (control_hz * timestep))``,
recording both wheels' torque and speed at each step for the energy. The physics runs at the
scene's fixed step with its integrator (implicitfast). After each control period it checks, in
order:

1. NaN / inf in the pose read-out, or a MuJoCo warning counter that rose (bad qpos / qvel / qacc /
   ctrl, contact or constraint buffer full, ...) -> failure; every metric but the time is NaN;
2. a contact between a robot geom and a shelf or wall geom -> failure ``"collision with <geom>"``
   (with ``stop_on_collision=False`` the run goes on and counts contact events instead);
3. the controller's ``done`` (its control point within 5 cm of the last waypoint): the commands
   become zero, and the run ends once the robot has stopped (`REST_SPEED`);
4. the time limit -> failure.

A finished run succeeds only if the control point also came within the arrival radius of every
target the path visits, and if the plan itself succeeded: a `Path` whose ``success`` is False is
driven all the same but fails with ``"plan failed: <path.failure>"``.

The default time limit is ``3 * nominal_time + 30`` s: the polyline at the controller's speed
(0.12 m/s by default) plus every heading change at its in-place turn rate (1.2 rad/s).

Checks happen at the control rate, so a contact that starts and ends within one control period
(50 ms at the default 20 Hz, 6 mm of travel at 0.12 m/s) is not seen; a robot driving into a shelf
stays in contact and is. MuJoCo itself checks qpos, qvel and qacc at every step (a NaN, inf or
value over 1e10 raises a warning and resets the state), so the warning counters catch a blow-up
within the period in which it happens.

Energy in this model: the wheel hinges carry Coulomb friction standing for rolling resistance
(``frictionloss``), the caster's small sliding friction stands for its own, and the tendon
``tyre_scrub`` resists yawing with the tyres' and the caster's torsional friction (tyre scrub);
all four are `energy.Friction`, see models/pioneer3dx/README.md. The drive train
(`energy.DriveTrain`: motors, gearboxes, drivers, electronics) turns each wheel's torque and speed
at every physics step into battery power. The torque is the one the integrator applied over the
step (`energy.applied_torque`), not the start-of-step force MuJoCo reports, and the speed the one
at the step's end (the one the wheel turned at).

Metrics (`SimResult`), from samples taken at the control rate (trapezoidal rule) except the energies:

* distance: length of the polyline through the sampled axle-centre positions, m;
* effort: the chapter 4.4 wheel-velocity metric, ``integral sqrt(w_L^2 + w_R^2) dt`` of the
  measured wheel joint speeds, rad. Driving straight at v it grows as ``sqrt(2) v / r`` per second;
* mechanical energy: ``sum_i integral max(0, tau_i w_i) dt`` of applied actuator torque times
  joint speed, clipped per wheel, J: the positive mechanical work the motors deliver. Summed at
  every physics step (rectangle rule), not at the control rate: the velocity actuators' torque
  changes with each ramp step and each command;
* motor energy, battery energy (J) and mean battery power (W): `energy.run_energy` of the same
  per-step torques and speeds;
* tracking error: distance of the axle centre to the waypoint polyline (all of it: the return leg
  of a reversal lies on the outward leg), RMS and max over the samples. Samples are evenly spaced
  in time, so the RMS is time-weighted, ``sqrt(integral e^2 dt / T)``: standing still while turning
  in place counts for as long as it lasts, unlike an RMS over arc length.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path as FilePath

import mujoco
import numba
import numpy as np

from .drive import PIONEER_DRIVE_LOOP, DriveLoop, DriveLoopState
from .energy import HALF_TRACK, PIONEER_DRIVE_TRAIN, DriveTrain, RunEnergy, applied_torque, run_energy, wheel_power
from .files import atomic_output
from .grid import GridMap
from .path import Path
from .robot import PIONEER_3DX
from .scene import (
    ARC_SCRUB,
    CONTACT_SENSOR,
    LEFT_ACTUATOR,
    LEFT_JOINT,
    RIGHT_ACTUATOR,
    RIGHT_JOINT,
    ROBOT_BODY,
    WHEEL_SENSORS,
    compile_scene,
    obstacle_geom_ids,
    robot_geom_ids,
    set_robot_pose,
)

CONTROL_HZ = 20.0
"""Default control rate, Hz."""
TRAJECTORY_COLUMNS = ("t", "x", "y", "yaw", "left", "right", "v", "omega")
"""Trajectory columns: time s, axle centre x m, y m, heading rad (unwrapped), measured left and
right wheel speeds rad/s, forward speed of the axle centre m/s, yaw rate rad/s."""


@dataclass(frozen=True, eq=False)
class SimResult:
    """Outcome and metrics of one closed-loop run (units in the docstrings of `simulate`).

    Attributes:
        success: the controller finished (last waypoint reached), the control point came within
            the arrival radius of every target on the path, the plan succeeded, nothing failed.
        failure: None on success, else why the run stopped. With ``stop_on_collision=False`` a
            run that touched an obstacle fails with ``"collision with <geom>"``, followed by
            ``"; then <reason>"`` if it did not reach the end either.
        time: simulated time at the end of the run, s.
        distance: axle-centre path length, m.
        effort: integral of sqrt(w_L^2 + w_R^2) dt, rad.
        mechanical_energy: positive actuator work, clipped at zero per wheel, J.
        motor_energy: electrical energy the two motor drivers draw from the battery, J.
        battery_energy: motor energy plus the electronics' constant draw over the run, J.
        mean_power: battery energy / time, W.
        tracking_rms, tracking_max: axle-centre distance to the waypoint polyline, m.
        contacts: robot-obstacle contact events (control periods with a contact after one without).
        steps: physics steps taken.
        control_dt: control period, s.
        t, x, y, yaw, left, right, v, omega: the trajectory at the control rate, float64 (n,)
            each (see `TRAJECTORY_COLUMNS`).
        period_motor_energy: the motor energy of each control period, J, float64 (n - 1,): period
            k runs from sample k to k + 1 (their sum is ``motor_energy``); None for an invalid run.
    """

    success: bool
    failure: str | None
    time: float
    distance: float
    effort: float
    mechanical_energy: float
    motor_energy: float
    battery_energy: float
    mean_power: float
    tracking_rms: float
    tracking_max: float
    contacts: int
    steps: int
    control_dt: float
    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    yaw: np.ndarray
    left: np.ndarray
    right: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    period_motor_energy: np.ndarray | None = None

    @property
    def energy(self) -> float:
        """Alias of `mechanical_energy` (the field's old name), J; kept for one release."""
        return self.mechanical_energy

    @property
    def trajectory(self) -> np.ndarray:
        """float64 (n, 8), columns `TRAJECTORY_COLUMNS`."""
        return np.column_stack([getattr(self, c) for c in TRAJECTORY_COLUMNS])

    def save_csv(self, path: str | os.PathLike) -> FilePath:
        """Write the trajectory as CSV with a header row; atomic (temp file, then rename)."""
        path = FilePath(path)
        with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as f:
            np.savetxt(f, self.trajectory, delimiter=",", fmt="%.17g", header=",".join(TRAJECTORY_COLUMNS),
                       comments="")
        return path

    def __repr__(self) -> str:
        status = "ok" if self.success else f"failed: {self.failure}"
        return (f"SimResult({status}, {self.time:.1f} s, {self.distance:.2f} m, effort {self.effort:.1f} rad, "
                f"battery {self.battery_energy:.1f} J, tracking rms {100 * self.tracking_rms:.1f} cm)")


def load_trajectory_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read a CSV written by `SimResult.save_csv`: column name -> float64 (n,)."""
    with open(path, encoding="utf-8") as f:
        names = f.readline().strip().split(",")
        data = np.loadtxt(f, delimiter=",", ndmin=2)
    if data.size == 0:
        data = data.reshape(0, len(names))
    return {name: data[:, i].copy() for i, name in enumerate(names)}


def polyline_distance(points: np.ndarray, waypoints: np.ndarray) -> np.ndarray:
    """Distance (m) of each of ``points`` (n, 2) to the polyline through ``waypoints`` (m, 2)."""
    points = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 2)
    w = np.ascontiguousarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if len(w) == 1:
        return np.hypot(*(points - w[0]).T)
    a, ab = w[:-1], w[1:] - w[:-1]
    ab2 = np.maximum((ab * ab).sum(axis=1), 1e-300)
    out = np.empty(len(points))
    _polyline_distance(points, np.ascontiguousarray(a), np.ascontiguousarray(ab), ab2, out)
    return out


@numba.njit(cache=True)
def _polyline_distance(points, a, ab, ab2, out) -> None:
    """`polyline_distance` per point: the least distance to the segments from ``a`` along ``ab``
    (squared lengths ``ab2``), each point's projection clamped to its segment."""
    for i in range(points.shape[0]):
        best = np.inf
        px, py = points[i, 0], points[i, 1]
        for k in range(a.shape[0]):
            apx, apy = px - a[k, 0], py - a[k, 1]
            t = min(max((apx * ab[k, 0] + apy * ab[k, 1]) / ab2[k], 0.0), 1.0)
            dx, dy = apx - t * ab[k, 0], apy - t * ab[k, 1]
            best = min(best, math.sqrt(dx * dx + dy * dy))
        out[i] = best


def nominal_time(waypoints: np.ndarray, start_yaw: float, speed: float = 0.12, turn_rate: float = 1.2) -> float:
    """Time (s) to drive the waypoint polyline at ``speed`` m/s plus every heading change (from
    ``start_yaw`` to the first segment and at each vertex) at ``turn_rate`` rad/s."""
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    seg = np.diff(w, axis=0)
    seg = seg[np.hypot(*seg.T) > 1e-9]
    if len(seg) == 0:
        return 0.0
    angles = np.concatenate([[start_yaw], np.arctan2(seg[:, 1], seg[:, 0])])
    turns = np.abs((np.diff(angles) + np.pi) % (2 * np.pi) - np.pi)
    return float(np.hypot(*seg.T).sum() / speed + turns.sum() / turn_rate)


def _yaw(qw: float, qx: float, qy: float, qz: float) -> float:
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


@numba.njit(cache=True)
def _read_robot(qpos, qvel, qa: int, va: int, lv: int, rv: int, ox: float, oy: float):
    """`_RobotState.read` (compiled: it runs at every control period): the free joint's pose at
    ``qpos[qa:]`` and velocity at ``qvel[va:]``, the axle centre at (ox, oy) in the chassis frame,
    the wheel speeds at ``qvel[lv]``, ``qvel[rv]``."""
    px, py, qw, qx, qy, qz = qpos[qa], qpos[qa + 1], qpos[qa + 3], qpos[qa + 4], qpos[qa + 5], qpos[qa + 6]
    vx, vy, omega = qvel[va], qvel[va + 1], qvel[va + 5]
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    c, s = math.cos(yaw), math.sin(yaw)
    # Free joint: linear velocity of the body origin in the world frame, angular in the body
    # frame; the chassis stays level, so the world yaw rate is the body-frame z rate.
    vx -= omega * (s * ox + c * oy)
    vy += omega * (c * ox - s * oy)
    return px + c * ox - s * oy, py + s * ox + c * oy, yaw, c * vx + s * vy, omega, qvel[lv], qvel[rv]


def _check_positive_finite(name: str, value) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return value


class _RobotState:
    """Reads the axle centre's pose and speeds, and the wheel speeds, from MjData."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ROBOT_BODY)
        jfree = int(model.body_jntadr[body])
        self.qa, self.va = int(model.jnt_qposadr[jfree]), int(model.jnt_dofadr[jfree])
        wheel_j = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in (LEFT_JOINT, RIGHT_JOINT)]
        self.lv, self.rv = (int(model.jnt_dofadr[j]) for j in wheel_j)
        # Axle centre in the chassis frame: midway between the wheel hinges (on the ground plane).
        rot = data.xmat[body].reshape(3, 3)
        mid = 0.5 * (data.xanchor[wheel_j[0]] + data.xanchor[wheel_j[1]])
        self.ox, self.oy, _ = (rot.T @ (mid - data.xpos[body])).tolist()
        self.qpos, self.qvel = data.qpos, data.qvel

    def read(self) -> tuple[float, float, float, float, float, float, float]:
        """(x, y, yaw, v, omega, left, right): the axle centre's pose and speeds (m, m, rad, m/s,
        rad/s) and the measured wheel speeds (rad/s)."""
        return _read_robot(self.qpos, self.qvel, self.qa, self.va, self.lv, self.rv, self.ox, self.oy)

    def pose(self) -> tuple[float, float, float, float, float]:
        """(x, y, yaw, v, omega) of the axle centre: m, m, rad, m/s, rad/s."""
        return self.read()[:5]

    def wheel_speeds(self) -> tuple[float, float]:
        return self.qvel.item(self.lv), self.qvel.item(self.rv)


class _ContactCheck:
    """Finds robot-obstacle contacts: from the chassis contact sensor (`scene.CONTACT_SENSOR`)
    when the model has it, else in MjData.contact; the geom's name only when there is one."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        robot_ids = np.asarray(list(robot_geom_ids(model)), dtype=np.int64)
        obstacle_ids = np.asarray(list(obstacle_geom_ids(model)), dtype=np.int64)
        self.pair = np.zeros((model.ngeom, model.ngeom), dtype=bool)  # robot geom x obstacle geom
        self.pair[np.ix_(robot_ids, obstacle_ids)] = True
        self.pair[np.ix_(obstacle_ids, robot_ids)] = True
        self.is_obstacle = np.zeros(model.ngeom, dtype=bool)
        self.is_obstacle[obstacle_ids] = True
        self.obstacles = frozenset(obstacle_ids.tolist())
        self.model = model
        sensor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, CONTACT_SENSOR)
        self.sensordata = data.sensordata
        self.count = int(model.sensor_adr[sensor]) if sensor >= 0 else -1

    def obstacle_touched(self, data: mujoco.MjData) -> str | None:
        """The name of an obstacle geom the robot touches, or None."""
        if self.count >= 0 and not self.sensordata.item(self.count):
            return None
        if not data.ncon:
            return None
        g = data.contact.geom
        if self.obstacles.isdisjoint(g.ravel().tolist()):  # cheap pre-test: wheels on the floor
            return None
        hits = self.pair[g[:, 0], g[:, 1]]
        if not hits.any():
            return None
        g1, g2 = (int(i) for i in g[int(np.argmax(hits))])
        obstacle = g2 if self.is_obstacle[g2] else g1
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, obstacle) or f"geom {obstacle}"


STEPPINGS = ("period", "per_step")
"""How `simulate` calls MuJoCo: ``period``, one ``mj_step(model, data, nstep)`` per control
period whose wheel commands hold (one per physics step while the firmware ramps), the wheel torques
and speeds of every step read from the sensors' history; ``per_step``, one ``mj_step`` per
physics step with the torques and speeds copied after each (the stepping before the history;
the benchmark checks that both give the same metrics). The physics is the same."""


class _WheelLog:
    """Both wheels' reported actuator torque (N m) and speed (rad/s) at the start of each physics
    step; `step` advances MuJoCo and records them. The four sensors (`scene.WHEEL_SENSORS`) are
    adjacent in ``data.sensordata``. With ``history`` (the sensors keep `scene.WHEEL_HISTORY`
    samples in ``data.history``, MuJoCo 3.5 and later) MuJoCo steps up to that many steps per call
    and the samples are copied once per call, one block; without it, one step per call and one
    ``sensordata`` row copy per step. `arrays` turns them into the torque the integrator applied and
    the speed it turned the wheel at (`energy.applied_torque`)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, history: bool = True):
        ids = [model.sensor(name).id for name in WHEEL_SENSORS]
        adr = [int(model.sensor_adr[i]) for i in ids]
        if adr != list(range(adr[0], adr[0] + 4)):
            raise ValueError(f"the sensors {WHEEL_SENSORS} must be adjacent and in this order")
        self.source = data.sensordata[adr[0] : adr[0] + 4]
        acts = [model.actuator(name).id for name in (LEFT_ACTUATOR, RIGHT_ACTUATOR)]
        self.damping, self.force_range = servo_damping(model, acts)
        joints = model.actuator_trnid[acts, 0]
        self.dofs = model.jnt_dofadr[joints]
        self.qvel = data.qvel
        self.samples = _history_samples(model, ids) if history else 0
        self.n = 0  # steps recorded
        if self.samples:
            width = 2 + 2 * self.samples  # per sensor: [phase, cursor, times..., values...]
            h0 = int(model.sensor_historyadr[ids[0]])
            self.block = data.history[h0 : h0 + 4 * width]
            self.chunks = np.empty((1024, 4 * width))
            self.sizes = np.empty(1024, dtype=np.int64)
            self.nchunks = 0
        else:
            self.buf = np.empty((4096, 4))
        self.room = self.samples  # steps the history can take before its samples must be copied

    def step(self, model: mujoco.MjModel, data: mujoco.MjData, n: int) -> None:
        """``n`` physics steps with the controls in ``data.ctrl``, recorded."""
        if n <= self.room:  # the usual case: one call, the history holds them all
            mujoco.mj_step(model, data, n)
            self.room -= n
            if not self.room:
                self.flush()
            return
        if not self.samples:
            if self.n + n > len(self.buf):
                self.buf = np.concatenate([self.buf, np.empty((max(n, len(self.buf)), 4))])
            buf, source, step = self.buf, self.source, mujoco.mj_step
            for i in range(self.n, self.n + n):
                step(model, data)
                buf[i] = source
            self.n += n
            return
        while n:
            k = min(n, self.room)
            mujoco.mj_step(model, data, k)
            self.room -= k
            n -= k
            if not self.room:
                self.flush()

    def flush(self) -> None:
        """Copy the samples of the steps taken since the last copy out of the history."""
        pending = self.samples - self.room
        if not pending:
            return
        if self.nchunks == len(self.chunks):
            self.chunks = np.concatenate([self.chunks, np.empty_like(self.chunks)])
            self.sizes = np.concatenate([self.sizes, np.empty_like(self.sizes)])
        self.chunks[self.nchunks] = self.block
        self.sizes[self.nchunks] = pending
        self.nchunks += 1
        self.n += pending
        self.room = self.samples

    def _rows(self) -> np.ndarray:
        """(n_steps, 4): the recorded sensor rows in time order."""
        if not self.samples:
            return self.buf[: self.n]
        self.flush()
        m, c = self.samples, self.nchunks
        blocks = self.chunks[:c].reshape(c, 4, 2 + 2 * m)
        sizes = self.sizes[:c]
        cursor = blocks[:, 0, 1].astype(np.int64)  # index of the newest sample, the same for all four
        j = np.arange(m)
        pos = (cursor[:, None] - sizes[:, None] + 1 + j) % m  # oldest to newest of each chunk
        values = np.take_along_axis(blocks[:, :, 2 + m :], np.repeat(pos[:, None, :], 4, axis=1), axis=2)
        keep = j[None, :] < sizes[:, None]
        return values.transpose(0, 2, 1)[keep]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(applied torque, speed at the end of the step), each (n_steps, 2), columns (left,
        right); call it while ``data`` still holds the state after the last step."""
        b = self._rows()
        force, before = b[:, :2], b[:, 2:]
        after = np.vstack([before[1:], self.qvel[self.dofs][None]]) if len(b) else before
        return applied_torque(force, before, after, self.damping, self.force_range), after


def _history_samples(model: mujoco.MjModel, sensors) -> int:
    """The history length the wheel sensors share, if they keep adjacent histories of the same
    length (`scene.WHEEL_HISTORY`), else 0."""
    if not hasattr(model, "sensor_historyadr"):
        return 0
    n = model.sensor_history[sensors, 0]
    adr = model.sensor_historyadr[sensors]
    if n[0] < 1 or (n != n[0]).any() or (adr < 0).any():
        return 0
    width = 2 + 2 * int(n[0])
    return int(n[0]) if (np.diff(adr) == width).all() else 0


def servo_damping(model: mujoco.MjModel, actuators) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """The implicit damping kv (N m s/rad) of velocity actuators ``actuators`` under the model's
    integrator (0 for Euler and RK4, which apply the reported force), and their force limits
    (low, high), N m, for `energy.applied_torque`."""
    acts = np.asarray(actuators, dtype=np.int64)
    implicit = model.opt.integrator in (mujoco.mjtIntegrator.mjINT_IMPLICIT, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    damping = -model.actuator_biasprm[acts, 2] if implicit else np.zeros(len(acts))
    limited = model.actuator_forcelimited[acts].astype(bool)
    low = np.where(limited, model.actuator_forcerange[acts, 0], -np.inf)
    high = np.where(limited, model.actuator_forcerange[acts, 1], np.inf)
    return damping, (low, high)


REST_SPEED = 0.01
"""After the controller is done the run goes on until both wheels turn slower than this, rad/s
(1 mm/s at the tyre), and the drive loop holds no command: the robot has stopped."""
SETTLE_LIMIT = 5.0
"""Longest wait for the robot to stop after the controller is done, s."""


def simulate(grid_map: GridMap, path: Path, controller, *, timestep: float | None = None,
             control_hz: float = CONTROL_HZ, time_limit: float | None = None, model: mujoco.MjModel | None = None,
             stop_on_collision: bool = True, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN,
             drive_loop: DriveLoop = PIONEER_DRIVE_LOOP, stepping: str = "period") -> SimResult:
    """Run ``controller`` along ``path`` on ``grid_map`` in MuJoCo.

    Args:
        grid_map: the map (the scene's shelves and walls).
        path: the path; its start pose places the robot, its waypoints are the reference. A path
            whose ``success`` is False is still driven, but the result is a failure
            ``"plan failed: <path.failure>"``.
        controller: an object with ``reset(waypoints)``, ``__call__(x, y, yaw) -> (left, right)``
            (rad/s) and a ``done`` attribute, e.g. `control.VectorFieldController`.
        timestep: physics step, s; None keeps the model's (the scene's default, 0.01 s with
            implicitfast). A model passed in gets its own timestep back when the call returns.
        control_hz: control rate, Hz; the control period is the nearest whole number of physics
            steps (20 Hz: 5 steps of 10 ms). 20 Hz keeps the controller's share of the run time
            small; 50 Hz changes the lars_map1 tracking error by less than 0.1 mm.
        time_limit: simulated seconds before giving up; None: ``3 * nominal_time + 30``.
        model: a compiled scene to reuse (from ``compile_scene(grid_map)``); the robot is moved to
            the start pose in a fresh MjData. None compiles one.
        stop_on_collision: stop at the first robot-obstacle contact (else count contact events).
        drive_train: motors, gearboxes, drivers and electronics for the energy metrics
            (`energy.DriveTrain`).
        drive_loop: firmware acceleration limits, command latency and pose noise between the
            controller and the wheels (`drive.DriveLoop`; ``DriveLoop.ideal()`` for none).
        stepping: ``"period"`` (one MuJoCo call per control period where the commands hold) or
            ``"per_step"`` (one call per physics step); the same physics (`STEPPINGS`).

    Returns:
        A `SimResult`.

    Raises:
        ValueError: a parameter that is not a positive finite number (timestep, control_hz,
            time_limit), a drive_train / drive_loop of the wrong type, or an unknown stepping.
    """
    if timestep is not None:
        timestep = _check_positive_finite("timestep", timestep)
    control_hz = _check_positive_finite("control_hz", control_hz)
    if time_limit is not None:
        time_limit = _check_positive_finite("time_limit", time_limit)
    if not isinstance(drive_train, DriveTrain):
        raise ValueError(f"drive_train must be an energy.DriveTrain, got {type(drive_train).__name__}")
    if not isinstance(drive_loop, DriveLoop):
        raise ValueError(f"drive_loop must be a drive.DriveLoop, got {type(drive_loop).__name__}")
    if stepping not in STEPPINGS:
        raise ValueError(f"stepping must be one of {STEPPINGS}, got {stepping!r}")
    if model is None:
        model = compile_scene(grid_map, start=path.start)
    saved_timestep, saved_tendons = model.opt.timestep, model.tendon_frictionloss.copy()
    try:  # the model is the caller's: leave it as it was, also on KeyboardInterrupt
        if timestep is not None:
            model.opt.timestep = timestep
        return _run(grid_map, path, controller, model, control_hz, time_limit, stop_on_collision,
                    drive_train, drive_loop, stepping)
    finally:
        model.opt.timestep = saved_timestep
        model.tendon_frictionloss[:] = saved_tendons


def _run(grid_map, path, controller, model, control_hz, time_limit, stop_on_collision, drive_train,
         drive_loop, stepping) -> SimResult:
    dt = model.opt.timestep
    nsub = max(1, int(round(1.0 / (control_hz * dt))))
    control_dt = nsub * dt
    waypoints = path.waypoints(grid_map)
    x0, y0 = waypoints[0]
    yaw0 = path.start.yaw
    if time_limit is None:
        speed = getattr(controller, "speed", 0.12)
        turn_rate = getattr(controller, "turn_rate", speed / getattr(controller, "lookahead", 0.10))
        time_limit = 3.0 * nominal_time(waypoints, yaw0, speed, turn_rate) + 30.0

    data = mujoco.MjData(model)
    set_robot_pose(model, data, float(x0), float(y0), float(yaw0))  # runs mj_forward
    robot = _RobotState(model, data)
    contacts = _ContactCheck(model, data)
    la, ra = actuators = tuple(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
                               for n in (LEFT_ACTUATOR, RIGHT_ACTUATOR))
    wheels = _WheelLog(model, data, history=stepping == "period")
    loop = DriveLoopState(drive_loop, control_dt, nsub, getattr(controller, "robot", PIONEER_3DX))
    warning_counts = data.warning.number  # a live view of the counters
    warnings0 = warning_counts.tobytes()

    arc_scrub = _arc_scrub(model)
    controller.reset(waypoints)
    read, command, step, touched_obstacle = robot.read, loop.step, wheels.step, contacts.obstacle_touched
    out = loop.out
    observe = loop.observe if drive_loop.noisy else None
    ctrl = data.ctrl
    x, y, yaw, v, omega, wl, wr = read()
    rows = [(0.0, x, y, yaw, wl, wr, v, omega)]
    failure: str | None = None
    first_collision: str | None = None
    contacts_count, in_contact, steps = 0, False, 0
    t0 = data.time
    t = 0.0
    finished, done_at, success, invalid = False, 0.0, False, False
    while True:
        if not finished:
            left, right = controller(*observe(x, y, yaw)) if observe else controller(x, y, yaw)
            finished, done_at = bool(controller.done), t
        if finished:
            left = right = 0.0
            if (loop.idle and abs(wl) < REST_SPEED and abs(wr) < REST_SPEED) or t - done_at >= SETTLE_LIMIT:
                success = True
                break
        elif t >= time_limit - 0.5 * dt:  # the clock is a sum of steps: 200 x 0.05 s < 10 s
            failure = f"time limit {time_limit:.1f} s reached"
            break
        if arc_scrub is not None:  # on an arc wider than the half-track: the reduced scrub
            tendon, full, reduced = arc_scrub
            model.tendon_frictionloss[tendon] = reduced if abs(v) > abs(omega) * HALF_TRACK else full
        if command(left, right, ctrl, actuators) == 1:  # held all period (in ctrl): one MuJoCo call
            step(model, data, nsub)
        else:
            _control_period(data, (la, ra), out, wheels, nsub, model)
        steps += nsub
        x, y, yaw, v, omega, wl, wr = read()

        # MuJoCo checks qpos, qvel and qacc itself at every step (a NaN, inf or huge value raises a
        # warning and resets the state), so the counters catch a blow-up; the read-out is checked too.
        if not math.isfinite(x + y + yaw + v + omega):
            failure, invalid = "NaN or inf in the state", True
            break
        if warning_counts.tobytes() != warnings0:
            hit = [mujoco.mjtWarning(i).name for i, n in enumerate(data.warning.number) if n]
            failure, invalid = f"MuJoCo warning: {', '.join(hit)}", True
            break
        t = data.time - t0
        rows.append((t, x, y, yaw, wl, wr, v, omega))
        touched = touched_obstacle(data)
        if touched is not None:
            if not in_contact:
                contacts_count += 1
            if first_collision is None:
                first_collision = f"collision with {touched}"
            if stop_on_collision:
                failure = first_collision
                break
        in_contact = touched is not None

    if first_collision is not None and failure != first_collision:
        # stop_on_collision=False: it touched, then finished or stopped for another reason.
        failure = first_collision if failure is None else f"{first_collision}; then {failure}"
    traj = np.array(rows, dtype=np.float64)
    traj[:, 3] = np.unwrap(traj[:, 3])
    if failure is None:
        failure = _missed_target(grid_map, path, controller, traj)
    if not path.success:
        failure = f"plan failed: {path.failure}" + ("" if failure is None else f"; then {failure}")
    success = success and failure is None
    # After a reset MuJoCo's clock restarts: the run ended one period after the last good sample.
    end_time = float(traj[-1, 0] + control_dt) if invalid else float(data.time - t0)
    return _result(success, failure, traj, waypoints, wheels, dt, control_dt, steps, contacts_count,
                   drive_train, invalid, end_time=end_time)


def _arc_scrub(model: mujoco.MjModel) -> tuple[int, float, float] | None:
    """(tendon id, friction turning in place, friction on arcs) of the ``tyre_scrub`` tendon when
    the scene charges less scrub on arcs (`scene.ARC_SCRUB`, `energy.Friction.arc_scrub`), else None."""
    numeric = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_NUMERIC, ARC_SCRUB)
    if numeric < 0:
        return None
    share, scrub = model.numeric_data[model.numeric_adr[numeric] : model.numeric_adr[numeric] + 2].tolist()
    tendon = model.tendon("tyre_scrub").id
    full = float(model.tendon_frictionloss[tendon])
    return tendon, full, full - (1.0 - share) * scrub


def _control_period(data, actuators: tuple[int, int], commands, wheels: _WheelLog, nsub: int, model) -> None:
    """``nsub`` physics steps, one per row of the drive loop's wheel ``commands`` (the firmware
    ramps the setpoints at every step; a period whose commands hold is one MuJoCo call, in
    `_run`), the wheel torques and speeds of each step recorded (`_WheelLog.step`). Per step for
    the energy: the actuator force jumps when the command changes and settles within ~20 ms, so
    sampling the power at the control rate would miss ~5 % of it."""
    ctrl = data.ctrl
    la, ra = actuators
    for left, right in commands[:nsub].tolist():
        ctrl[la] = left
        ctrl[ra] = right
        wheels.step(model, data, 1)


def _missed_target(grid_map: GridMap, path: Path, controller, traj: np.ndarray) -> str | None:
    """A failure message if the control point never came within the arrival radius of one of the
    targets the path visits (but the start cell's: the robot starts on it), else None."""
    d = getattr(controller, "lookahead", 0.10)
    radius = getattr(controller, "arrival_radius", 0.05)
    cx = traj[:, 1] + d * np.cos(traj[:, 3])
    cy = traj[:, 2] + d * np.sin(traj[:, 3])
    for k, cell in enumerate(grid_map.targets):
        if not path.visited >> k & 1 or tuple(cell) == path.start.cell:
            continue
        tx, ty = grid_map.cell_to_world(cell)
        closest = float(np.hypot(cx - tx, cy - ty).min())
        if closest > radius:
            return f"control point never within {100 * radius:g} cm of target {k + 1} (closest {100 * closest:.1f} cm)"
    return None


def _result(success, failure, traj, waypoints, wheels, dt, control_dt, steps, contacts, drive_train, invalid,
            end_time) -> SimResult:
    t, xs, ys = traj[:, 0], traj[:, 1], traj[:, 2]
    nan = float("nan")
    period_energy = None
    if invalid:  # after a MuJoCo reset or a NaN the state is garbage: no metric but time is valid
        distance = effort = rms = worst = nan
        energy = RunEnergy(nan, nan, nan, nan)
    else:
        speed_norm = np.hypot(traj[:, 4], traj[:, 5])
        effort = float(np.sum(0.5 * (speed_norm[1:] + speed_norm[:-1]) * np.diff(t))) if len(t) > 1 else 0.0
        distance = float(np.hypot(np.diff(xs), np.diff(ys)).sum())
        err = polyline_distance(traj[:, 1:3], waypoints)
        rms, worst = float(np.sqrt(np.mean(err**2))), float(err.max())
        torque, speed = wheels.arrays()
        energy = run_energy(torque, speed, dt, end_time, drive_train)
        periods = len(t) - 1
        per_step = wheel_power(torque, speed, drive_train)[1].sum(axis=1) * dt
        if periods and len(per_step) == steps and steps % periods == 0:
            period_energy = per_step.reshape(periods, steps // periods).sum(axis=1)
    return SimResult(
        success=success,
        failure=failure,
        time=end_time,
        distance=distance,
        effort=effort,
        mechanical_energy=energy.mechanical,
        motor_energy=energy.motor,
        battery_energy=energy.battery,
        mean_power=energy.mean_power,
        tracking_rms=rms,
        tracking_max=worst,
        contacts=contacts,
        steps=steps,
        control_dt=control_dt,
        **{c: traj[:, i].copy() for i, c in enumerate(TRAJECTORY_COLUMNS)},
        period_motor_energy=period_energy,
    )


@dataclass(frozen=True)
class StraightLinePower:
    """Steady straight-line driving on an open floor at one speed (`straight_line_power`).

    Attributes:
        speed: commanded speed, m/s (both wheels at speed / wheel radius).
        body_speed: the speed the axle centre made good over the window, m/s.
        motion_power: what the two motor drivers draw from the battery, W (the motors' share of
            the battery power; the electronics come on top).
        mechanical_power: the wheels' mechanical power, W.
        servo_sag: the wheels' mean speed error, relative (negative: slow).
        slip: (r * wheel speed - body speed) / body speed.
    """

    speed: float
    body_speed: float
    motion_power: float
    mechanical_power: float
    servo_sag: float
    slip: float


def straight_line_power(speed: float, *, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN, friction=None,
                        timestep: float | None = None, accel: float | None = None, settle: float = 1.0,
                        window: float = 2.0) -> StraightLinePower:
    """The motion power of driving straight at ``speed`` m/s on an open floor (`scene.robot_scene`):
    both wheels ramped up at the firmware's ``accel`` (m/s^2; default `drive.DriveLoop`'s
    translational acceleration), held ``settle`` s, then measured over ``window`` s, every
    physics step's applied torque and speed through `energy.run_energy`. This is what Mei, Lu, Hu
    and Lee measured on a Pioneer 3-DX (`energy.PUBLISHED_MOTION_POWER`).

    Raises:
        ValueError: a speed, time or acceleration that is not a positive finite number.
    """
    from .energy import PIONEER_FRICTION, run_energy
    from .scene import DEFAULT_TIMESTEP, robot_scene

    speed = _check_positive_finite("speed", speed)
    settle, window = _check_positive_finite("settle", settle), _check_positive_finite("window", window)
    accel = _check_positive_finite("accel", PIONEER_DRIVE_LOOP.linear_accel if accel is None else accel)
    model = robot_scene(PIONEER_FRICTION if friction is None else friction,
                        DEFAULT_TIMESTEP if timestep is None else _check_positive_finite("timestep", timestep)).compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    dt = model.opt.timestep
    acts = [model.actuator(n).id for n in (LEFT_ACTUATOR, RIGHT_ACTUATOR)]
    wheels = _WheelLog(model, data)
    w = speed / PIONEER_3DX.wheel_radius
    ramp = max(1, math.ceil(speed / accel / dt))
    for k in range(1, ramp + 1):
        data.ctrl[acts] = w * min(1.0, k / ramp)
        wheels.step(model, data, 1)
    wheels.step(model, data, max(1, round(settle / dt)))
    wheels.flush()
    first, x0 = wheels.n, float(data.qpos[0])
    n = max(1, round(window / dt))
    wheels.step(model, data, n)
    torque, spd = (a[first:] for a in wheels.arrays())
    body = (float(data.qpos[0]) - x0) / (n * dt)
    energy = run_energy(torque, spd, dt, n * dt, drive_train)
    mean_w = float(spd.mean())
    return StraightLinePower(speed=speed, body_speed=body, motion_power=energy.motor / (n * dt),
                             mechanical_power=energy.mechanical / (n * dt), servo_sag=mean_w / w - 1.0,
                             slip=(PIONEER_3DX.wheel_radius * mean_w - body) / body)
