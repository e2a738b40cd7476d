"""Energy from wheel to battery: the drive train of the Pioneer 3-DX, and the scene's friction.

MuJoCo gives, at every physics step, each wheel's joint torque ``tau`` (N m, the torque the
velocity actuator applied over the step, `applied_torque`) and speed ``w`` (rad/s, the speed at
the end of the step, the one the implicit integrator turns the wheel by). `wheel_power` turns
them into what the battery pays, per wheel, with a brushed DC motor behind a gearbox and a PWM
driver:

* motor speed ``w_m = G w`` (gear ratio G);
* motor torque: driving (``tau w >= 0``) the motor supplies the wheel torque plus the gearbox
  loss, ``tau_m = tau / (G eta_g)``; braking (``tau w < 0``) the gearbox loss helps, so the motor
  only takes ``tau_m = eta_g tau / G``. On top, whenever it turns, the gearmotor's own no-load
  drag: ``k_t i_0 sat(w / w_0) + b w_m`` (Coulomb: the no-load current i_0 times k_t, smoothed
  below ``w_0`` = `DRAG_SMOOTHING` so that a wheel at rest costs nothing; viscous: b), the torque
  that draws a DC motor's no-load current (Hughes and Drury, chapter 3: the no-load current
  supplies the friction and windage torque). It is what a gearmotor turning freely draws, so it
  does not go through the gearbox efficiency, which is the load-dependent loss;
* current ``i = tau_m / k_t`` (torque constant k_t, N m/A, = back-EMF constant in V s/rad);
* motor terminal power ``p_m = k_t i w_m + R i^2 = tau_m w_m + R i^2`` (back-EMF power plus the
  copper loss in the armature resistance R);
* battery side of the driver: ``p_m / eta_d`` when ``p_m >= 0``. When the motor generates
  (``p_m < 0``) the battery gets ``eta_d p_m`` back with regenerative braking, else nothing
  (the driver burns it: ``regenerative_braking=False``, the default).

The electronics (microcontroller, sonar, on-board computer, the driver's own supply) draw
``electronics_power`` W for as long as the robot is on. Per run (`run_energy`):

* mechanical energy: ``sum over wheels of integral max(0, tau w) dt`` (clipped per wheel: one
  wheel braking does not pay for the other driving);
* motor energy: the battery energy that goes into the two motor drivers, J;
* battery energy: motor energy + ``electronics_power * T``, J; mean power: battery energy / T, W.

Every parameter's source is in models/pioneer3dx/README.md ("Drive train").
Equations: any DC-motor text, e.g. Hughes and Drury, "Electric Motors and Drives", 4th ed.,
chapter 3 (the DC motor's steady-state equations V = E + I R, E = k w, T = k I).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np


@dataclass(frozen=True)
class DriveTrain:
    """One wheel's motor, gearbox and driver (the same for both wheels), and the electronics.

    Attributes:
        torque_constant: motor torque constant k_t, N m/A (= back-EMF constant, V s/rad).
        armature_resistance: motor terminal resistance R, ohm.
        gear_ratio: motor revolutions per wheel revolution, G.
        gearbox_efficiency: eta_g in (0, 1].
        driver_efficiency: eta_d in (0, 1] (PWM H-bridge, battery to motor terminals).
        electronics_power: constant draw of everything but the motors while on, W.
        regenerative_braking: return generated power to the battery (times eta_d).
        no_load_current: the gearmotor's Coulomb drag as motor current, A (torque k_t i_0 at
            the motor whenever it turns).
        viscous_drag: the gearmotor's viscous drag at the motor shaft, N m s/rad.

    The two drag terms are fitted so that the straight-line motion power matches the Pioneer
    3-DX's measured ``P = 0.29 + 7.4 v`` W (`PUBLISHED_MOTION_POWER`; the fit and its residuals
    in models/pioneer3dx/README.md, "Drive train").
    """

    torque_constant: float = 0.0229
    armature_resistance: float = 0.71
    gear_ratio: float = 38.3
    gearbox_efficiency: float = 0.8
    driver_efficiency: float = 0.9
    electronics_power: float = 15.0
    regenerative_braking: bool = False
    no_load_current: float = 0.284
    viscous_drag: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "regenerative_braking":
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError(f"DriveTrain.regenerative_braking must be a bool, got {value!r}")
                continue
            if not (isinstance(value, (int, float)) and np.isfinite(value)):
                raise ValueError(f"DriveTrain.{f.name} must be a finite number, got {value!r}")
        for name in ("torque_constant", "gear_ratio"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DriveTrain.{name} must be positive, got {getattr(self, name)}")
        for name in ("armature_resistance", "electronics_power", "no_load_current", "viscous_drag"):
            if getattr(self, name) < 0:
                raise ValueError(f"DriveTrain.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("gearbox_efficiency", "driver_efficiency"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"DriveTrain.{name} must be in (0, 1], got {getattr(self, name)}")


PUBLISHED_MOTION_POWER = (0.29, 7.4)
"""(intercept W, slope W s/m) of the Pioneer 3-DX's motion power, ``P = 0.29 + 7.4 v``, measured
and fitted on the robot at constant speeds by Mei, Lu, Hu and Lee, "Deployment of mobile robots
with energy and timing constraints", IEEE Transactions on Robotics 22(3), 2006 (their ICAR 2005
case study of the same robot, "A case study of mobile robot's energy consumption and
conservation techniques", finds motion under half of its average power). The coefficients are
those others quote and use for the P3-DX; the copies of the paper searchable here show only its
opening pages, so they were not re-read from it."""


def published_motion_power(speed) -> np.ndarray:
    """`PUBLISHED_MOTION_POWER` at ``speed`` (m/s), W."""
    a, b = PUBLISHED_MOTION_POWER
    return a + b * np.asarray(speed, dtype=np.float64)


PIONEER_DRIVE_TRAIN = DriveTrain()
"""The default drive train (sources in models/pioneer3dx/README.md)."""


DRAG_SMOOTHING = 0.01
"""Wheel speed, rad/s (1 mm/s at the tyre), below which the gearmotors' Coulomb drag falls
linearly to zero: a wheel the servo holds at rest, jittering by 1e-4 rad/s, draws no no-load
current (the sign of its speed would flip the full drag from step to step)."""


def drag_torque(speed, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN) -> np.ndarray:
    """The gearmotor's no-load drag at the motor shaft, N m, at wheel speed ``speed`` (rad/s):
    ``k_t i_0 clip(w / DRAG_SMOOTHING, -1, 1) + b G w``."""
    speed = np.asarray(speed, dtype=np.float64)
    d = drive_train
    coulomb = d.torque_constant * d.no_load_current * np.clip(speed / DRAG_SMOOTHING, -1.0, 1.0)
    return coulomb + d.viscous_drag * d.gear_ratio * speed


def motor_current(torque, speed, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN) -> np.ndarray:
    """Motor current (A) for wheel torque ``torque`` (N m) at wheel speed ``speed`` (rad/s): the
    load through the gearbox plus the gearmotor's no-load drag (`drag_torque`)."""
    torque = np.asarray(torque, dtype=np.float64)
    speed = np.asarray(speed, dtype=np.float64)
    driving = torque * speed >= 0.0
    g, eta = drive_train.gear_ratio, drive_train.gearbox_efficiency
    motor_torque = np.where(driving, torque / (g * eta), torque * eta / g)
    if drive_train.no_load_current or drive_train.viscous_drag:
        motor_torque = motor_torque + drag_torque(speed, drive_train)
    return motor_torque / drive_train.torque_constant


def wheel_power(torque, speed, drive_train: DriveTrain = PIONEER_DRIVE_TRAIN) -> tuple[np.ndarray, np.ndarray]:
    """Mechanical power ``tau w`` and the battery power the wheel's driver draws, W, elementwise.

    Args:
        torque: wheel joint torque(s), N m (any shape).
        speed: wheel speed(s), rad/s (same shape).

    Returns:
        (mechanical power, battery power); the second is negative only with regenerative braking.
    """
    d = drive_train
    torque = np.asarray(torque, dtype=np.float64)
    speed = np.asarray(speed, dtype=np.float64)
    current = motor_current(torque, speed, d)
    terminal = d.torque_constant * current * (d.gear_ratio * speed) + d.armature_resistance * current**2
    if d.regenerative_braking:
        battery = np.where(terminal >= 0.0, terminal / d.driver_efficiency, terminal * d.driver_efficiency)
    else:
        battery = np.maximum(terminal, 0.0) / d.driver_efficiency
    return torque * speed, battery


def applied_torque(force, speed_before, speed_after, damping, force_range) -> np.ndarray:
    """The torque a velocity servo really applied over each physics step of an implicit integrator.

    MuJoCo reports a velocity actuator's force at the start of a step, ``kv (ctrl - w_i)``
    (``actuator_force``, the ``actuatorfrc`` sensor). The ``implicit`` and ``implicitfast``
    integrators treat that force's velocity term implicitly: they solve ``(M + h kv) a = f`` for
    the acceleration, so over the step the joint feels
    ``kv (ctrl - w_(i+1)) = force - kv (w_(i+1) - w_i)`` (MuJoCo documentation, "Computation:
    Numerical integration"; a user reports the same in MuJoCo's GitHub discussion #3652). A
    clamped force (at an end of ``forcerange``) has no velocity derivative and is applied as
    reported; `tests/test_energy.py` checks both cases against the momentum a bare wheel gains in
    a step. During a ramp the reported force leads the applied one by ``kv h`` times the wheel's
    angular acceleration: 0.15 N m at 5 ms and 0.3 N m at 10 ms in the firmware's 0.3 m/s^2 ramp
    (3.1 rad/s^2 at the wheel), enough to raise the motor energy of a turn by 20 % at 10 ms.

    Args:
        force: reported actuator forces, N m, one row per step (any shape matching the others).
        speed_before, speed_after: joint speeds at the start and the end of each step, rad/s.
        damping: the servos' implicit damping kv, N m s/rad (0 for an explicit integrator: the
            reported force is then the applied one).
        force_range: (low, high) force limits, N m, broadcast against ``force``
            (``(-inf, inf)`` for an unlimited actuator).

    Returns:
        The applied torque, N m, shaped like ``force``.
    """
    force = np.asarray(force, dtype=np.float64)
    low, high = (np.asarray(v, dtype=np.float64) for v in force_range)
    clamped = (force <= low) | (force >= high)
    corrected = force - np.asarray(damping, dtype=np.float64) * (np.asarray(speed_after) - np.asarray(speed_before))
    return np.where(clamped, force, corrected)


@dataclass(frozen=True)
class RunEnergy:
    """Energy of one run, J, and its mean battery power, W (see the module docstring)."""

    mechanical: float
    motor: float
    battery: float
    mean_power: float


def run_energy(torque, speed, dt: float, duration: float,
               drive_train: DriveTrain = PIONEER_DRIVE_TRAIN) -> RunEnergy:
    """Energies of a run from per-physics-step wheel torques and speeds.

    Args:
        torque, speed: (n_steps, n_wheels) N m and rad/s, one row per physics step.
        dt: physics step, s (rectangle rule: each row holds for one step).
        duration: the run's time, s (the electronics draw for all of it; the mean power's divisor).

    Returns:
        A `RunEnergy`; mean power is NaN for a run of zero duration.
    """
    mech, battery = wheel_power(torque, speed, drive_train)
    mechanical = float(np.maximum(mech, 0.0).sum() * dt)
    motor = float(battery.sum() * dt)
    total = motor + drive_train.electronics_power * duration
    return RunEnergy(mechanical, motor, total, total / duration if duration > 0 else float("nan"))


WHEEL_LOAD = 33.7
"""Static normal force on each drive wheel, N: 9 kg x 9.81 m/s^2 = 88.3 N, less the caster's
20.8 N (the centre of mass lies 4.7 cm behind the axle, the caster 0.20 m), shared by two wheels.
`tests/test_energy.py` checks it against MuJoCo's contact forces at rest."""
CASTER_LOAD = 20.8
"""Static normal force on the caster, N (see `WHEEL_LOAD`)."""
CASTER_ARM = 0.20
"""Distance of the caster's contact behind the axle, m (pioneer3dx.xml)."""
HALF_TRACK = 0.165
"""Half the distance between the drive wheels' contacts, m (pioneer3dx.xml, `robot.PIONEER_3DX`)."""


@dataclass(frozen=True)
class Friction:
    """The scene's uncertain friction parameters (sources and ranges in models/pioneer3dx/README.md).

    Attributes:
        rolling_resistance: drive-wheel rolling-resistance coefficient c_rr (force / normal load).
            Applied as Coulomb friction at each wheel hinge, ``c_rr * WHEEL_LOAD * wheel radius``
            N m (``frictionloss``): the same torque rolling would cost, at a hinge, not at the
            contact, because MuJoCo's rolling friction needs condim 6 (slower and softer).
        tyre_torsional: torsional friction of each drive wheel's contact, m: the contact resists
            spinning about its normal with ``tyre_torsional * normal force`` N m. It is the tyre
            scrub of a turn in place: a patch of radius a with sliding friction mu gives
            ``(2/3) mu a``.
        caster_rolling_resistance: the caster's rolling resistance coefficient (a swivel
            caster resists motion in any direction with ``c * normal force`` once swivelled). The
            caster itself is a frictionless sphere: half of this force, times the wheel radius,
            sits in each wheel hinge's friction (`hinge_frictionloss`: the same in straight
            driving), and what that leaves out in a turn in the tendon (`caster_yaw_torque`).
            As sliding friction of the sphere it set the chassis pitching above 0.35 m/s.
        caster_torsional: the caster's swivel and tyre-scrub resistance to yawing, m.
        arc_scrub: the share of the tyre scrub (`scrub_torque`) charged while the robot drives
            an arc wider than its half-track (both wheels turning forwards, or both backwards);
            1 (the default): the Coulomb moment at any radius; 0: only while it turns in place
            or pivots. A rolling tyre's scrub moment falls as the path radius grows (it is
            largest turning on the spot); the two ends bracket it (`qlmujoco.simulate` sets the
            tendon's friction at every control period from the measured speeds).

    Both torsional terms act together as `scrub_torque`; with `caster_yaw_torque` they are the
    Coulomb friction of the ``tyre_scrub`` tendon in pioneer3dx.xml (the yaw angle, through the
    wheels), `tendon_frictionloss`.
    """

    rolling_resistance: float = 0.015
    tyre_torsional: float = 0.01
    caster_rolling_resistance: float = 0.015
    caster_torsional: float = 0.005
    arc_scrub: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"Friction.{f.name} must be a finite number >= 0, got {value!r}")
        if self.arc_scrub > 1:
            raise ValueError(f"Friction.arc_scrub must be in [0, 1], got {self.arc_scrub!r}")

    def wheel_frictionloss(self, wheel_radius: float) -> float:
        """The drive wheel's own rolling resistance as a torque at its hinge, N m."""
        return self.rolling_resistance * WHEEL_LOAD * wheel_radius

    def hinge_frictionloss(self, wheel_radius: float) -> float:
        """The wheel hinge's Coulomb friction torque, N m: the wheel's rolling resistance and half
        the caster's (`wheel_frictionloss` + ``c * CASTER_LOAD * r / 2``)."""
        return self.wheel_frictionloss(wheel_radius) + 0.5 * self.caster_rolling_resistance * CASTER_LOAD * wheel_radius

    def scrub_torque(self) -> float:
        """The moment that resists the robot yawing through tyre scrub, N m: each contact's
        torsional friction times its static load, summed over both tyres and the caster."""
        return 2.0 * self.tyre_torsional * WHEEL_LOAD + self.caster_torsional * CASTER_LOAD

    def caster_yaw_torque(self) -> float:
        """The caster's rolling resistance that the hinges leave out of a turn, N m of yaw moment:
        turning in place the caster rolls on a circle of `CASTER_ARM`, dissipating
        ``c N_c CASTER_ARM`` per radian, of which the hinge shares carry ``c N_c HALF_TRACK``."""
        return self.caster_rolling_resistance * CASTER_LOAD * (CASTER_ARM - HALF_TRACK)

    def tendon_frictionloss(self) -> float:
        """The ``tyre_scrub`` tendon's Coulomb friction, N m: `scrub_torque` + `caster_yaw_torque`."""
        return self.scrub_torque() + self.caster_yaw_torque()


PIONEER_FRICTION = Friction()
"""The default friction (the values in models/pioneer3dx/pioneer3dx.xml)."""


MOTION_PHASES = ("cruise", "ramp", "in_place", "corner")
"""The parts of a run's motion `motion_parts` splits its motor energy and time into."""
CRUISE_SHARE = 0.95
"""A straight control period counts as cruise at this share of the cruise speed or more."""
CORNER_YAW_RATE = 0.25
"""A control period counts as turning (corner or in place) above this yaw rate, rad/s: a 90-degree
corner at the corner speed yaws at about 1 rad/s, the heading loop's corrections on a straight
below 0.1 rad/s."""


def motion_phase(v, omega, cruise_speed: float, half_track: float = HALF_TRACK) -> np.ndarray:
    """Per sample, the index into `MOTION_PHASES` of what the robot does at forward speed ``v``
    (m/s) and yaw rate ``omega`` (rad/s): **in place** where the inner wheel stands or turns
    backwards (``|v| <= |omega| * half_track``, a pivot or tighter) and it yaws; **corner** where it
    yaws faster than `CORNER_YAW_RATE` on a wider arc; **cruise** on a straight at `CRUISE_SHARE`
    of ``cruise_speed`` or more; **ramp** for the rest (speeding up, slowing down, standing)."""
    v = np.abs(np.asarray(v, dtype=np.float64))
    w = np.abs(np.asarray(omega, dtype=np.float64))
    turning = w > CORNER_YAW_RATE
    in_place = turning & (v <= w * half_track)
    corner = turning & ~in_place
    cruise = ~turning & (v >= CRUISE_SHARE * cruise_speed)
    return np.select([in_place, corner, cruise], [2, 3, 0], default=1)


def motion_parts(t, v, omega, period_energy, cruise_speed: float, electronics_power: float,
                 half_track: float = HALF_TRACK) -> dict:
    """A run's battery energy and time split by what the robot was doing (`motion_phase`).

    Args:
        t, v, omega: the trajectory's samples (s, m/s, rad/s), (n,) each (`SimResult`).
        period_energy: the motor energy of each control period, J, (n - 1,); period k runs from
            sample k to k + 1 and is classed by the mean of its two samples' speeds.
        cruise_speed: m/s. electronics_power: W, drawn for the whole run.

    Returns:
        ``electronics_energy_j`` (power x the run's time) and, per phase of `MOTION_PHASES`,
        ``<phase>_energy_j`` (motor energy) and ``<phase>_time_s``; ``turn_energy_j`` =
        in place + corner. The energies add up to motor energy + electronics energy.
    """
    t = np.asarray(t, dtype=np.float64)
    e = np.asarray(period_energy, dtype=np.float64)
    if len(e) != len(t) - 1:
        raise ValueError(f"period_energy needs one value per control period ({len(t) - 1}), got {len(e)}")
    mid = lambda a: 0.5 * (np.asarray(a, dtype=np.float64)[1:] + np.asarray(a, dtype=np.float64)[:-1])  # noqa: E731
    phase = motion_phase(mid(v), mid(omega), cruise_speed, half_track)
    dt = np.diff(t)
    out = {"electronics_energy_j": float(electronics_power * (t[-1] - t[0])) if len(t) else 0.0}
    for k, name in enumerate(MOTION_PHASES):
        out[f"{name}_energy_j"] = float(e[phase == k].sum())
        out[f"{name}_time_s"] = float(dt[phase == k].sum())
    out["turn_energy_j"] = out["in_place_energy_j"] + out["corner_energy_j"]
    return out
