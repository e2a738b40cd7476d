"""The real robot's drive loop between the path-following controller and the wheels.

On the dissertation's robot (section 2.2.2.2) the controller runs on a computer that reads the pose
from the motion-capture system and sends (v, omega) to the Pioneer through ROS and ROSARIA; the
Pioneer's ARCOS firmware then ramps its wheel setpoints towards the command at limited
accelerations. `DriveLoop` models that chain, each part switchable:

1. **pose noise** (off by default): the controller sees the pose with Gaussian noise of standard
   deviation ``position_noise`` (m, on x and y) and ``yaw_noise`` (rad), from a seeded generator.
   The dissertation's OptiTrack "tracks the robot's position and orientation with millimetre
   precision": `MOCAP_NOISE` is 1 mm and 0.2 degrees (the latter an assumption).
2. **command latency** (``latency`` s, default 0.1): a command takes effect this long after the
   pose it was computed from (motion capture, network, ROS, ARCOS's 100 ms SIP cycle). Applied in
   whole control periods (0.1 s = 2 periods at 20 Hz).
3. **acceleration limits** like ARCOS's: the translational setpoint moves towards the commanded v
   by at most ``linear_accel`` (speeding up) or ``linear_decel`` (slowing down or reversing) m/s^2,
   the rotational one towards omega by ``angular_accel`` / ``angular_decel`` rad/s^2. Defaults:
   the firmware's factory values TransAccel = TransDecel = 300 mm/s^2 and RotAccel = RotDecel =
   100 deg/s^2 (Pioneer 3 Operations Manual, MobileRobots 2006, ARCOS FLASH parameter table, as
   quoted by Pioneer users; MobileRobots' MobileSim uses 0.3 m/s^2, 0.6 m/s^2 and 100 deg/s^2 for
   its p3dx model). Sources in docs/robot_model.md, "Physical execution in MuJoCo".
4. **yaw-rate cap** ``max_yaw_rate`` (default 300 deg/s, the P3-DX datasheet's top rotation speed).

The setpoints are then turned into wheel speeds (`control.wheel_commands`, which keeps the
curvature when a wheel would exceed its limit). `None` switches a limit off; ``latency=0`` and zero
noise switch those off. ``DriveLoop.ideal()`` switches everything off (the controller's wheel
speeds go straight to the wheels, as before this module existed).

The ramp runs at every physics step (10 ms), as the firmware's does at its servo rate: ramping at
the 20 Hz control rate instead would kick the wheel torque at every 50 ms stair and raise the
motor energy of a 90-degree turn in place by 9 % (vector field, `experiments.manoeuvres` setup).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numba
import numpy as np

from .control import _saturate
from .robot import PIONEER_3DX, DiffDrive

MOCAP_NOISE = (0.001, math.radians(0.2))
"""(position m, yaw rad) noise standard deviations for motion-capture feedback: "millimetre
precision" (dissertation section 2.2.1, OptiTrack); the yaw figure is an assumption."""


@dataclass(frozen=True)
class DriveLoop:
    """Parameters of the drive loop (see the module docstring); None switches a limit off.

    Attributes:
        linear_accel, linear_decel: translational acceleration / deceleration limits, m/s^2.
        angular_accel, angular_decel: rotational acceleration / deceleration limits, rad/s^2.
        max_yaw_rate: yaw-rate cap, rad/s.
        latency: command latency, s (rounded to whole control periods; 0 for none).
        position_noise: standard deviation of the x and y the controller sees, m.
        yaw_noise: standard deviation of the heading the controller sees, rad.
        seed: seed of the pose-noise generator.
    """

    linear_accel: float | None = 0.3
    linear_decel: float | None = 0.3
    angular_accel: float | None = math.radians(100.0)
    angular_decel: float | None = math.radians(100.0)
    max_yaw_rate: float | None = math.radians(300.0)
    latency: float = 0.1
    position_noise: float = 0.0
    yaw_noise: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "seed":
                if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
                    raise ValueError(f"DriveLoop.seed must be an integer, got {value!r}")
                continue
            if value is None and f.name in ("latency", "position_noise", "yaw_noise"):
                raise ValueError(f"DriveLoop.{f.name} must be a number (0 switches it off), got None")
            if value is None:
                continue
            if not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"DriveLoop.{f.name} must be a finite number or None, got {value!r}")
            if f.name in ("latency", "position_noise", "yaw_noise"):
                if value < 0:
                    raise ValueError(f"DriveLoop.{f.name} must be >= 0, got {value}")
            elif not value > 0:
                raise ValueError(f"DriveLoop.{f.name} must be positive (None switches it off), got {value}")

    @classmethod
    def ideal(cls) -> "DriveLoop":
        """No limits, no latency, no noise: the controller's wheel speeds reach the wheels."""
        return cls(None, None, None, None, None, 0.0, 0.0, 0.0)

    def with_mocap_noise(self, seed: int = 0) -> "DriveLoop":
        """This loop with `MOCAP_NOISE` switched on, seeded with ``seed``."""
        return replace(self, position_noise=MOCAP_NOISE[0], yaw_noise=MOCAP_NOISE[1], seed=seed)

    @property
    def noisy(self) -> bool:
        return self.position_noise > 0 or self.yaw_noise > 0


PIONEER_DRIVE_LOOP = DriveLoop()
"""The default drive loop: firmware limits and 100 ms latency, no pose noise."""


def _limit(value: float | None) -> float:
    """A limit for the compiled ramps: NaN for None (no limit)."""
    return math.nan if value is None else float(value)


@numba.njit(cache=True)
def _ramp_value(current: float, target: float, accel: float, decel: float, dt: float) -> float:
    """`_ramp` with NaN for an absent limit (compiled)."""
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    limit = accel if speeding_up else decel
    if math.isnan(limit):
        return target
    step = limit * dt
    return current + max(-step, min(step, target - current))


def _ramp(current: float, target: float, accel: float | None, decel: float | None, dt: float) -> float:
    """Move ``current`` towards ``target`` by at most ``accel * dt`` when speeding up (same sign,
    larger magnitude) and ``decel * dt`` otherwise (slowing down, or reversing through zero: the
    whole swing at the deceleration limit). A limit of None lets the setpoint jump."""
    return _ramp_value(float(current), float(target), _limit(accel), _limit(decel), float(dt))


@numba.njit(cache=True)
def _reached_in_one_step(current: float, target: float, accel: float, decel: float, h: float) -> bool:
    """Whether `_ramp_into` from ``current`` gives ``target`` at every step (the same floating-point
    test): no limit (NaN), or a ramp that neither reverses through zero nor needs more than one step."""
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    limit = accel if speeding_up else decel
    if math.isnan(limit):
        return True
    if not (speeding_up or current * target > 0.0 or target == 0.0):
        return False
    step = limit * h if target > current else -limit * h
    return (current + step - target) * step >= 0.0


@numba.njit(cache=True)
def _ramp_into(current: float, target: float, accel: float, decel: float, h: float, out, col: int) -> None:
    """``len(out)`` successive `_ramp` steps of ``h`` seconds from ``current`` into ``out[:, col]``
    (NaN limits: none); in closed form when the ramp neither changes limit nor crosses zero
    within the period."""
    n = out.shape[0]
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    limit = accel if speeding_up else decel
    if current == target or math.isnan(limit):
        for k in range(n):
            out[k, col] = target
        return
    if speeding_up or current * target > 0.0 or target == 0.0:
        step = limit * h if target > current else -limit * h
        for k in range(1, n + 1):
            value = current + k * step
            out[k - 1, col] = target if (value - target) * step >= 0.0 else value
        return
    for k in range(n):  # reversing through zero: deceleration, then acceleration
        current = _ramp_value(current, target, accel, decel, h)
        out[k, col] = current


def _ramp_steps(current: float, target: float, accel: float | None, decel: float | None, h: float,
                n: int) -> list[float]:
    """``n`` successive `_ramp` steps of ``h`` seconds from ``current``; the same values, in closed
    form when the ramp neither changes limit nor crosses zero within the period."""
    out = np.empty((n, 1))
    _ramp_into(float(current), float(target), _limit(accel), _limit(decel), float(h), out, 0)
    return out[:, 0].tolist()


# The drive loop's state and parameters as arrays for the compiled `_drive_command`:
# ``state`` = [v, omega, index of the oldest queued command]; ``queue`` = (latency periods, 2)
# ring of (v, omega) commands on their way; ``params`` as in `DriveLoopState.__init__`.
_V, _OMEGA, _HEAD = 0, 1, 2


@numba.njit(cache=True)
def _drive_command(state, queue, params, left: float, right: float, out, ctrl, la: int, ra: int) -> int:
    """`DriveLoopState.command` (compiled): the wheel speeds for the next control period into
    ``out`` ((substeps, 2), rad/s); returns how many rows hold them: 1 when one pair holds for the
    whole period (also written to ``ctrl[la]``, ``ctrl[ra]``), else one row per physics step."""
    if not math.isfinite(left + right):
        out[0, 0], out[0, 1] = left, right  # let MuJoCo flag the bad control (mjWARN_BADCTRL)
        ctrl[la], ctrl[ra] = left, right
        return 1
    lin_acc, lin_dec, ang_acc, ang_dec, cap, h = params[0], params[1], params[2], params[3], params[4], params[5]
    r, track, top = params[6], params[7], params[8]
    v, omega = 0.5 * r * (left + right), r * (right - left) / track  # DiffDrive.body_speeds
    delay = queue.shape[0]
    if delay:
        head = int(state[_HEAD])
        queued_v, queued_omega = queue[head, 0], queue[head, 1]
        queue[head, 0], queue[head, 1] = v, omega
        state[_HEAD] = (head + 1) % delay
        v, omega = queued_v, queued_omega
    if not math.isnan(cap):
        omega = max(-cap, min(cap, omega))
    half = 0.5 * track
    if (v == state[_V] and omega == state[_OMEGA]) or (
            _reached_in_one_step(state[_V], v, lin_acc, lin_dec, h)
            and _reached_in_one_step(state[_OMEGA], omega, ang_acc, ang_dec, h)):
        state[_V], state[_OMEGA] = v, omega
        out[0, 0], out[0, 1] = _saturate(v, omega, half, r, top)
        ctrl[la], ctrl[ra] = out[0, 0], out[0, 1]
        return 1
    # The firmware ramps at every physics step.
    n = out.shape[0]
    _ramp_into(state[_V], v, lin_acc, lin_dec, h, out, 0)
    _ramp_into(state[_OMEGA], omega, ang_acc, ang_dec, h, out, 1)
    state[_V], state[_OMEGA] = out[n - 1, 0], out[n - 1, 1]
    if out[0, 0] == out[n - 1, 0] and out[0, 1] == out[n - 1, 1]:  # reached at the first step
        out[0, 0], out[0, 1] = _saturate(state[_V], state[_OMEGA], half, r, top)
        ctrl[la], ctrl[ra] = out[0, 0], out[0, 1]
        return 1
    # v and omega move monotonically within the period, so the wheel speeds peak at its ends.
    peak = 0.0
    for k in (0, n - 1):
        a, b = out[k, 0], out[k, 1]
        peak = max(peak, abs((a - b * half) / r), abs((a + b * half) / r))
    for k in range(n):
        a, b = out[k, 0], out[k, 1]
        if peak > top:
            out[k, 0], out[k, 1] = _saturate(a, b, half, r, top)
        else:
            out[k, 0], out[k, 1] = (a - b * half) / r, (a + b * half) / r
    return n


class DriveLoopState:
    """The running drive loop of one simulation: call `observe` on each measured pose and `command`
    on each controller output (every ``control_dt`` s, ``substeps`` physics steps); see `DriveLoop`.
    The arithmetic is the compiled `_drive_command` (it runs at every control period)."""

    def __init__(self, loop: DriveLoop, control_dt: float, substeps: int = 1, robot: DiffDrive = PIONEER_3DX):
        self.loop = loop
        self.robot = robot
        self.dt = float(control_dt)
        self.substeps = int(substeps)
        self.delay = int(round(loop.latency / self.dt))
        self._rng = np.random.default_rng(loop.seed) if loop.noisy else None
        self.state = np.zeros(3)
        self.queue = np.zeros((self.delay, 2))
        self.params = np.array([_limit(loop.linear_accel), _limit(loop.linear_decel), _limit(loop.angular_accel),
                                _limit(loop.angular_decel), _limit(loop.max_yaw_rate), self.dt / self.substeps,
                                robot.wheel_radius, robot.track, robot.max_wheel_speed])
        self.out = np.empty((self.substeps, 2))
        self._scratch = np.empty(2)  # `command` has no MjData.ctrl to write into

    @property
    def v(self) -> float:
        """The translational setpoint, m/s."""
        return float(self.state[_V])

    @property
    def omega(self) -> float:
        """The rotational setpoint, rad/s."""
        return float(self.state[_OMEGA])

    @property
    def idle(self) -> bool:
        """No motion commanded, and none on its way."""
        return self.state[_V] == 0.0 and self.state[_OMEGA] == 0.0 and not self.queue.any()

    def observe(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """The pose (m, m, rad) the controller sees."""
        if self._rng is None:
            return x, y, yaw
        nx, ny, nyaw = self._rng.standard_normal(3)
        lp = self.loop
        return x + lp.position_noise * nx, y + lp.position_noise * ny, yaw + lp.yaw_noise * nyaw

    def step(self, left: float, right: float, ctrl: np.ndarray, actuators: tuple[int, int]) -> int:
        """`command` into ``self.out``: returns how many of its rows hold the wheel speeds; 1: one
        pair for the whole period, also written into ``ctrl`` (MjData.ctrl) at ``actuators``
        (left, right); else one row per physics step."""
        return _drive_command(self.state, self.queue, self.params, float(left), float(right), self.out, ctrl,
                              actuators[0], actuators[1])

    def command(self, left: float, right: float) -> list[tuple[float, float]]:
        """Wheel speeds (rad/s) for each physics step of the next control period, given the
        controller's: one pair if they stay the same all period, else one pair per step."""
        n = self.step(left, right, self._scratch, (0, 1))
        return [(a, b) for a, b in self.out[:n].tolist()]
