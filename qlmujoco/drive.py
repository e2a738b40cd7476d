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
   its p3dx model). Sources in the README's "Physical execution in MuJoCo".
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
from collections import deque
from dataclasses import dataclass, fields, replace

import numpy as np

from .control import wheel_commands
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


def _ramp(current: float, target: float, accel: float | None, decel: float | None, dt: float) -> float:
    """Move ``current`` towards ``target`` by at most ``accel * dt`` when speeding up (same sign,
    larger magnitude) and ``decel * dt`` otherwise (slowing down, or reversing through zero: the
    whole swing at the deceleration limit). A limit of None lets the setpoint jump."""
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    limit = accel if speeding_up else decel
    if limit is None:
        return target
    step = limit * dt
    return current + max(-step, min(step, target - current))


def _ramp_steps(current: float, target: float, accel: float | None, decel: float | None, h: float,
                n: int) -> list[float]:
    """``n`` successive `_ramp` steps of ``h`` seconds from ``current``; the same values, in closed
    form when the ramp neither changes limit nor crosses zero within the period."""
    if current == target:
        return [target] * n
    speeding_up = current * target >= 0.0 and abs(target) > abs(current)
    limit = accel if speeding_up else decel
    if limit is None:
        return [target] * n
    if speeding_up or current * target > 0.0 or target == 0.0:
        step = limit * h if target > current else -limit * h
        return [target if (current + k * step - target) * step >= 0.0 else current + k * step for k in range(1, n + 1)]
    out = []
    for _ in range(n):  # reversing through zero: deceleration, then acceleration
        current = _ramp(current, target, accel, decel, h)
        out.append(current)
    return out


class DriveLoopState:
    """The running drive loop of one simulation: call `observe` on each measured pose and `command`
    on each controller output (every ``control_dt`` s, ``substeps`` physics steps); see `DriveLoop`."""

    def __init__(self, loop: DriveLoop, control_dt: float, substeps: int = 1, robot: DiffDrive = PIONEER_3DX):
        self.loop = loop
        self.robot = robot
        self.dt = float(control_dt)
        self.substeps = int(substeps)
        self.delay = int(round(loop.latency / self.dt))
        self._queue: deque[tuple[float, float]] = deque([(0.0, 0.0)] * self.delay)
        self._rng = np.random.default_rng(loop.seed) if loop.noisy else None
        self.v = 0.0
        self.omega = 0.0

    @property
    def idle(self) -> bool:
        """No motion commanded, and none on its way."""
        return self.v == 0.0 and self.omega == 0.0 and all(c == (0.0, 0.0) for c in self._queue)

    def observe(self, x: float, y: float, yaw: float) -> tuple[float, float, float]:
        """The pose (m, m, rad) the controller sees."""
        if self._rng is None:
            return x, y, yaw
        nx, ny, nyaw = self._rng.standard_normal(3)
        lp = self.loop
        return x + lp.position_noise * nx, y + lp.position_noise * ny, yaw + lp.yaw_noise * nyaw

    def command(self, left: float, right: float) -> list[tuple[float, float]]:
        """Wheel speeds (rad/s) for each physics step of the next control period, given the
        controller's: one pair if they stay the same all period, else one pair per step."""
        if not math.isfinite(left + right):
            return [(left, right)]  # let MuJoCo flag the bad control (mjWARN_BADCTRL)
        lp = self.loop
        v, omega = self.robot.body_speeds(left, right)
        if self.delay:
            self._queue.append((v, omega))
            v, omega = self._queue.popleft()
        if lp.max_yaw_rate is not None:
            omega = max(-lp.max_yaw_rate, min(lp.max_yaw_rate, omega))
        if v == self.v and omega == self.omega:
            return [wheel_commands(self.robot, v, omega)]
        # The firmware ramps at every physics step.
        h = self.dt / self.substeps
        vs = _ramp_steps(self.v, v, lp.linear_accel, lp.linear_decel, h, self.substeps)
        ws = _ramp_steps(self.omega, omega, lp.angular_accel, lp.angular_decel, h, self.substeps)
        self.v, self.omega = vs[-1], ws[-1]
        if vs[0] == vs[-1] and ws[0] == ws[-1]:  # reached at the first step (or no limit)
            return [wheel_commands(self.robot, self.v, self.omega)]
        robot = self.robot
        half, r = 0.5 * robot.track, robot.wheel_radius
        out = [((a - b * half) / r, (a + b * half) / r) for a, b in zip(vs, ws)]
        # v and omega move monotonically within the period, so the wheel speeds peak at its ends.
        top = robot.max_wheel_speed
        if max(abs(out[0][0]), abs(out[0][1]), abs(out[-1][0]), abs(out[-1][1])) > top:
            out = [wheel_commands(robot, a, b) for a, b in zip(vs, ws)]
        return out
