"""Path-following controllers: a `Path`'s waypoints in, wheel speeds out.

Both controllers steer a *control point* ``d = 0.10 m`` ahead of the wheel axle (dissertation
section 2.2.2.2: speed 0.12 m/s, control point 10 cm ahead, 5 cm arrival radius). A desired
control-point velocity ``F = (F_x, F_y)`` becomes body speeds by feedback linearisation of the
unicycle: the control point ``p = (x + d cos psi, y + d sin psi)`` moves with

    p_dot = [[cos psi, -d sin psi], [sin psi, d cos psi]] @ (v, omega)

so ``v = cos(psi) F_x + sin(psi) F_y`` and ``omega = (-sin(psi) F_x + cos(psi) F_y) / d`` make
``p_dot = F`` exactly. That inverse asks for reverse driving whenever F points behind the robot,
and reversing with the control point ahead is unstable in heading (the heading error obeys
``e_dot = -|F| sin(e) / d``, which repels from e = pi). `feedback_linearise` therefore never
reverses by default: when F points more than 90 degrees away from the heading the robot turns in
place towards it at ``|F| / d`` (1.2 rad/s at 0.12 m/s), which is continuous with the exact law at
90 degrees. This is how the grid paths' in-place turns happen: at the start (the first segment may
point behind the robot, even exactly behind: it then turns left) and at 180-degree reversals.

* `VectorFieldController`: the distance-based vector field over the waypoint polyline
  (Goncalves, Pimenta, Maia, Dutra and Pereira 2010, "Vector fields for robot navigation along
  time-varying curves in n-dimensions", IEEE T-RO 26(4); Rezende, Goncalves and Pimenta 2022,
  "Constructive time-varying vector fields for robot navigation", IEEE T-RO 38(2)).
* `WaypointController`: the law the dissertation ran on the real robot: 0.12 m/s from the control
  point straight at the current waypoint, next waypoint once within 0.05 m.

Both finish when the **control point** (the point the controller steers, as on the real robot) is
within ``arrival_radius`` (0.05 m) of the last waypoint; the axle then stands about ``d`` short of
it along the final approach direction. Both are called at a fixed control rate as
``controller(x, y, yaw) -> (left, right)`` in rad/s, after ``controller.reset(waypoints)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numba
import numpy as np

from .robot import PIONEER_3DX, DiffDrive

SPEED = 0.12
"""Reference speed of the control point, m/s (dissertation 2.2.2.2)."""
LOOKAHEAD = 0.10
"""Distance from the wheel axle centre to the control point, m (dissertation 2.2.2.2)."""
ARRIVAL_RADIUS = 0.05
"""A waypoint counts as reached when the control point is this close to it, m."""
K_F = 20.0
"""Convergence gain of the vector field, 1/m. Near the path the distance obeys
``D_dot = -(2/pi) v_r atan(k_f D)``, a time constant of ``pi / (2 k_f v_r)`` = 0.65 s at 0.12 m/s.
Chosen by measurement in MuJoCo, greedy Dijkstra tours of lars_map1 from 40 random start poses
(``python -m experiments.benchmark_physics --survey 40 --kf 5 10 20 40``), axle tracking error
RMS / max: k_f 5: 1.20 / 7.2 cm, 10: 1.07 / 5.6 cm, 20: 1.04 / 4.7 cm, 40: 1.04 / 4.6 cm. Beyond
20 only the corner cut of the 10 cm control point is left (a tractrix, 0.48 d = 4.8 cm at a
90-degree corner); 20 is the smallest gain that reaches it. Lower gains lose most after the
in-place turns at the start, where the control point swings 10 cm off the path."""
SLOW_RADIUS = 0.10
"""Within this distance of the last waypoint the vector field becomes an attractor whose speed
falls linearly to zero at the waypoint, m."""


@numba.njit(cache=True)
def _steer(fx: float, fy: float, c: float, s: float, d: float, side: int, turn_scale: float) -> tuple[float, float, int]:
    """(v, omega, side): `feedback_linearise` without reversing, the heading given by its cosine
    ``c`` and sine ``s``. ``side`` is the in-place turn's side to keep (+1 left, -1 right) or 0
    to choose it towards F; the side returned is 0 while F is within 90 degrees of the heading
    (the controllers pass it back in on the next call). In-place turns run at
    ``turn_scale * |F| / d`` (`_Follower`)."""
    along = c * fx + s * fy
    across = -s * fx + c * fy
    if along >= 0.0:
        return along, across / d, 0
    speed = math.hypot(fx, fy)
    if side == 0:
        side = 1 if across >= -1e-9 * speed else -1
    omega = speed / d if side > 0 else -speed / d
    return 0.0, omega * turn_scale, side


@numba.njit(cache=True)
def _saturate(v: float, omega: float, half: float, radius: float, top: float) -> tuple[float, float]:
    """(left, right) wheel speeds, rad/s, of body speeds (v, omega) on wheels of ``radius`` m
    ``half`` a track apart, both scaled down together if either exceeds ``top`` rad/s."""
    left, right = (v - omega * half) / radius, (v + omega * half) / radius
    peak = max(abs(left), abs(right))
    if peak > top:
        scale = top / peak
        left, right = left * scale, right * scale
    return left, right


def feedback_linearise(fx: float, fy: float, yaw: float, lookahead: float = LOOKAHEAD,
                       allow_reverse: bool = False, turn_sign: int = 0) -> tuple[float, float]:
    """Body speeds (v in m/s, omega in rad/s) that move the control point ``lookahead`` metres
    ahead of the axle with velocity (fx, fy) in m/s, robot heading ``yaw`` in rad.

    With ``allow_reverse`` the exact inverse of the control-point kinematics (v may be negative).
    Without it (the default), the same whenever (fx, fy) is within 90 degrees of the heading;
    beyond, v = 0 and the robot turns in place at ``|F| / lookahead``: to the left if ``turn_sign``
    > 0, to the right if < 0, and for 0 towards (fx, fy), to the left when it points exactly behind
    (to within 1e-9 rad, so that a yaw of float pi counts as exactly behind).
    Near "exactly behind" the shorter side flips with any lateral offset, so the controllers pass
    the side they started an in-place turn on until it ends (without that the robot chatters).
    """
    c, s = math.cos(yaw), math.sin(yaw)
    if allow_reverse:
        return c * fx + s * fy, (-s * fx + c * fy) / lookahead
    sign = 1 if turn_sign > 0 else (-1 if turn_sign < 0 else 0)
    v, omega, _ = _steer(float(fx), float(fy), c, s, float(lookahead), sign, 1.0)
    return v, omega


def wheel_commands(robot: DiffDrive, v: float, omega: float) -> tuple[float, float]:
    """(left, right) wheel speeds in rad/s for (v m/s, omega rad/s), both scaled down together if
    either exceeds ``robot.max_wheel_speed`` (the curvature v / omega is kept)."""
    return _saturate(float(v), float(omega), 0.5 * robot.track, robot.wheel_radius, robot.max_wheel_speed)


_TWO_OVER_PI = 2.0 / math.pi


@numba.njit(cache=True)
def _field(px: float, py: float, nx: float, ny: float, tx: float, ty: float, k_f: float,
           speed: float) -> tuple[float, float]:
    """`field_velocity` (compiled: the vector field runs at every control period)."""
    dx, dy = px - nx, py - ny
    dist = math.hypot(dx, dy)
    if dist < 1e-12:
        return speed * tx, speed * ty
    g = -_TWO_OVER_PI * math.atan(k_f * dist)
    h = math.sqrt(1.0 - g * g)
    fx = g * dx / dist + h * tx
    fy = g * dy / dist + h * ty
    norm = math.hypot(fx, fy)
    if norm < 1e-12:  # grad D = -T with G = -H: cannot happen for a nearest point; keep T
        return speed * tx, speed * ty
    return speed * fx / norm, speed * fy / norm


def field_velocity(px: float, py: float, nx: float, ny: float, tx: float, ty: float,
                   k_f: float = K_F, speed: float = SPEED) -> tuple[float, float]:
    """The distance-based vector field F = v_r (G grad D + H T) at point (px, py), m.

    (nx, ny) is the nearest point of the curve, (tx, ty) the unit tangent there. ``D`` is the
    distance from p to n, ``grad D = (p - n) / D``, ``G = -(2/pi) atan(k_f D)`` (pulls towards the
    curve, -> -1 far away) and ``H = sqrt(1 - G^2)`` (circulation along it, 1 on the curve).
    When grad D is perpendicular to T (n interior to a smooth curve) |F| = v_r by construction;
    at a polyline vertex or beyond an end it is not, and the sum is renormalised to v_r.
    Goncalves et al. 2010 (IEEE T-RO 26(4)), eq. for the static case of the time-varying field.
    """
    return _field(*(float(a) for a in (px, py, nx, ny, tx, ty, k_f, speed)))


def _clean_waypoints(waypoints) -> np.ndarray:
    """float64 (m, 2) with consecutive duplicates removed (zero-length segments have no tangent)."""
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    if len(w) == 0:
        raise ValueError("a path needs at least one waypoint")
    keep = np.ones(len(w), dtype=bool)
    keep[1:] = np.hypot(*(w[1:] - w[:-1]).T) > 1e-9
    return w[keep]


CORNER_DECEL = 0.3
"""Deceleration of the corner speed profile, m/s^2: the firmware's translational deceleration
(`drive.DriveLoop.linear_decel`, ARCOS TransDecel 300 mm/s^2)."""
CORNER_LEAD = 0.1
"""The corner speed profile starts braking this much earlier, s: the drive loop's command latency
(`drive.DriveLoop.latency`)."""


ROT_VEL_MAX = math.radians(100.0)
"""The firmware's rotational velocity limit, rad/s: ARCOS RotVelMax, factory default 100 deg/s (the
Pioneer 3 Operations Manual's FLASH table as quoted in the `bender_base` ROS package's notes; the
ceiling RotVelTop is 360 deg/s). The profiled law (``accel``) turns in place at it and never yaws
faster."""
ROT_ACCEL = math.radians(100.0)
"""The firmware's rotational acceleration and deceleration, rad/s^2: ARCOS RotAccel = RotDecel,
factory default 100 deg/s^2 (same table; `drive.DriveLoop.angular_accel`)."""
TRANS_ACCEL = 0.3
"""The firmware's translational acceleration and deceleration, m/s^2: ARCOS TransAccel = TransDecel,
factory default 300 mm/s^2 (same table; `drive.DriveLoop.linear_accel`). A setting of the robot,
not a physical limit (the ceiling TransAccelTop is 2000 mm/s^2)."""
HEADING_ERROR = 0.2
"""The heading error, rad (11 degrees), that the heading loop must take without asking more than
the firmware's rotational acceleration (`heading_gain_limit`): about what a corner leaves. An
assumption; the speed study runs its fastest speed with the resulting gain halved and doubled."""


def heading_gain_limit(heading_error: float = HEADING_ERROR, rot_accel: float = ROT_ACCEL) -> float:
    """The largest heading gain v / lookahead, 1/s, at which a heading oscillation of
    ``heading_error`` rad needs no more than the rotational acceleration ``rot_accel`` (rad/s^2):
    ``error * gain^2 <= alpha``, ``gain = sqrt(alpha / error)`` (2.95 /s for 0.2 rad at 100 deg/s^2)."""
    return math.sqrt(rot_accel / heading_error)


def firmware_corner_speed(lookahead: float = LOOKAHEAD, yaw_rate: float = ROT_VEL_MAX) -> float:
    """The corner speed of the profiled law, m/s: the speed ``v`` at which the exact linearisation's
    largest yaw rate, ``v / lookahead`` (heading error 90 degrees), is the firmware's rotational
    velocity limit: ``yaw_rate * lookahead`` (0.175 m/s for 100 deg/s and 0.10 m)."""
    return yaw_rate * lookahead


def trapezoid(distance: float, v_start: float, v_top: float, v_end: float, accel: float,
              decel: float) -> dict:
    """Closed form of a trapezoidal speed profile over ``distance`` m: from ``v_start`` speed up at
    ``accel`` m/s^2 to at most ``v_top``, cruise, slow down at ``decel`` to ``v_end`` (m/s) at the
    end. Where the straight is too short to reach ``v_top`` the profile is a triangle whose peak
    ``v_p`` solves ``(v_p^2 - v_start^2) / (2 accel) + (v_p^2 - v_end^2) / (2 decel) = distance``.
    Returns times (s) and distances (m) of the three parts and the peak speed (m/s):
    ``{"peak", "ramp_up_s", "ramp_up_m", "cruise_s", "cruise_m", "ramp_down_s", "ramp_down_m", "time_s"}``.
    Needs ``v_start, v_end <= v_top`` and a distance long enough to go from one to the other."""
    if not (distance >= 0 and accel > 0 and decel > 0 and 0 <= v_start <= v_top and 0 <= v_end <= v_top):
        raise ValueError("trapezoid needs distance >= 0, accel, decel > 0 and 0 <= v_start, v_end <= v_top")
    up = (v_top**2 - v_start**2) / (2 * accel)
    down = (v_top**2 - v_end**2) / (2 * decel)
    peak = v_top
    if up + down > distance:
        peak = math.sqrt((2 * accel * decel * distance + decel * v_start**2 + accel * v_end**2) / (accel + decel))
        if peak < max(v_start, v_end) - 1e-12:
            raise ValueError("the distance is too short to change between v_start and v_end")
        up = (peak**2 - v_start**2) / (2 * accel)
        down = (peak**2 - v_end**2) / (2 * decel)
    cruise = max(0.0, distance - up - down)
    t_up, t_down = (peak - v_start) / accel, (peak - v_end) / decel
    t_cruise = cruise / peak if peak > 0 else 0.0
    return {"peak": peak, "ramp_up_s": t_up, "ramp_up_m": up, "cruise_s": t_cruise, "cruise_m": cruise,
            "ramp_down_s": t_down, "ramp_down_m": down, "time_s": t_up + t_cruise + t_down}


def turn_distances(waypoints: np.ndarray) -> np.ndarray:
    """Per waypoint, how far the path runs on from it before it turns or ends, m: 0 at a waypoint
    where it turns and at the last one; the start counts as straight. ``waypoints``: (m, 2), no
    repeats (`_clean_waypoints`)."""
    w = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    out = np.zeros(len(w))
    seg = w[1:] - w[:-1]
    length = np.hypot(*seg.T) if len(seg) else np.zeros(0)
    for i in range(len(w) - 2, -1, -1):  # waypoint i > 0 turns if its two segments differ in direction
        a, b = seg[i - 1] / length[i - 1], seg[i] / length[i]
        straight = i == 0 or (abs(a[0] * b[1] - a[1] * b[0]) < 1e-9 and a @ b > 0)
        out[i] = length[i] + out[i + 1] if straight else 0.0
    return out


@numba.njit(cache=True)
def _profile(params, dyn, s: float) -> float:
    """The speed of the control point with ``s`` m to go to the next turn or the end: the cruise
    speed, or with a corner speed (``params[9]``, NaN: none) no more than the speed from which the
    firmware's deceleration (``params[10]``) reaches it there, braking ``params[11]`` s early.
    With the profiled law (``params[12]``, the acceleration, not NaN) also no more than the last
    period's speed (``dyn[0]``) plus ``accel * control_dt`` (a trapezoid along each straight), and
    never below the corner speed (the firmware ramps the first part)."""
    speed, corner = params[0], params[9]
    if math.isnan(corner) or corner >= speed:
        return speed
    room = max(0.0, s - params[11] * speed)
    out = min(speed, math.sqrt(corner * corner + 2.0 * params[10] * room))
    if not math.isnan(params[12]):
        out = max(corner, min(out, dyn[0] + params[12] * params[15]))
    return out


@numba.njit(cache=True)
def _retune(params, dyn, speed: float) -> None:
    """The profiled law's gains for the control point's speed this period (``dyn`` = [speed,
    lookahead, k_f]): lookahead ``max(d0, v / g)`` (g = ``params[14]``, `heading_gain_limit`) and
    the vector field's ``k_f = min(k_f0 d0 / d, k_f0 SPEED / v, pi^2 / (8 v T))``: the distance
    loop no faster against the heading loop than at the dissertation's tuning (k_f d = 2), its
    rate ``(2/pi) k_f v`` no faster than there (1.5 /s: at 0.3 m/s with k_f 19.7 the two loops
    hunted, the tour's time differing by 19 % between 10 ms and 1.25 ms physics steps), and a
    45-degree phase margin against the drive loop's latency T = ``params[11]``."""
    d0, k0 = params[1], params[2]
    dyn[0] = speed
    d = max(d0, speed / params[14])
    dyn[1] = d
    v = max(speed, 1e-9)
    dyn[2] = min(k0 * d0 / d, k0 * SPEED / v, math.pi * math.pi / (8.0 * v * params[11]))


# The controllers' state lives in small arrays that the compiled kernels below read and update:
# ``state`` = [segment or waypoint index, in-place turn side, done]; ``params`` as in `_params`;
# ``ahead`` = `turn_distances` of the waypoints.
_INDEX, _SIDE, _DONE = 0, 1, 2


@numba.njit(cache=True)
def _vf_desired(seg, end, ahead, params, dyn, state, px: float, py: float) -> tuple[float, float]:
    """`VectorFieldController.desired_velocity` on the controller's arrays (``seg``: per segment
    start x, y, unit tangent x, y, length; ``end``: the last waypoint; ``dyn``: see `_retune`)."""
    k_f, arrival, slow = dyn[2], params[3], params[4]
    ex, ey = end[0], end[1]
    r = math.hypot(ex - px, ey - py)
    last = seg.shape[0] - 1
    if last < 0:  # a one-waypoint path: done from the start
        return 0.0, 0.0
    k = state[_INDEX]
    ax, ay, tx, ty, length = seg[k, 0], seg[k, 1], seg[k, 2], seg[k, 3], seg[k, 4]
    u = (px - ax) * tx + (py - ay) * ty
    c = min(max(u, 0.0), length)
    nx, ny = ax + c * tx, ay + c * ty
    while k < last:
        bx, by, sx, sy, blen = seg[k + 1, 0], seg[k + 1, 1], seg[k + 1, 2], seg[k + 1, 3], seg[k + 1, 4]
        u1 = (px - bx) * sx + (py - by) * sy
        c = min(max(u1, 0.0), blen)
        nx1, ny1 = bx + c * sx, by + c * sy
        if u >= length or math.hypot(px - nx1, py - ny1) < math.hypot(px - nx, py - ny) - 1e-9:
            k, u, nx, ny, tx, ty, length = k + 1, u1, nx1, ny1, sx, sy, blen
        else:
            break
    state[_INDEX] = k
    speed = _profile(params, dyn, max(0.0, length - u) + ahead[k + 1])
    if k == last:
        if r <= arrival:
            state[_DONE] = 1
        if r < slow or u >= length:
            scale = speed / max(r, slow)
            return scale * (ex - px), scale * (ey - py)
    return _field(px, py, nx, ny, tx, ty, k_f, speed)


@numba.njit(cache=True)
def _wp_desired(points, ahead, params, dyn, state, px: float, py: float) -> tuple[float, float]:
    """`WaypointController.desired_velocity` on the controller's arrays (``points``: waypoints)."""
    arrival = params[3]
    while state[_DONE] == 0:
        i = state[_INDEX]
        wx, wy = points[i, 0], points[i, 1]
        r = math.hypot(wx - px, wy - py)
        if r > arrival:
            speed = _profile(params, dyn, r + ahead[i])
            return speed * (wx - px) / r, speed * (wy - py) / r
        if i == points.shape[0] - 1:
            state[_DONE] = 1
        else:
            state[_INDEX] = i + 1
    return 0.0, 0.0


@numba.njit(cache=True)
def _follow(kind: int, path, end, ahead, params, dyn, state, x: float, y: float, yaw: float) -> tuple[float, float]:
    """One controller call: (left, right) wheel speeds, rad/s, for axle centre (x, y) m and
    heading ``yaw`` rad; ``kind`` 0 the vector field (``path`` its segments), 1 the waypoint law
    (``path`` its waypoints). With a corner speed the robot turns in place at the corner speed's
    rate and never yaws faster than corner speed / lookahead (both speeds scaled down together,
    the path's curvature kept). With the profiled law (``params[12]`` not NaN) it turns in place
    at the firmware's rotational velocity (``params[13]``), never yaws faster, and retunes its
    lookahead and k_f to the speed it commands (`_retune`)."""
    d, corner = dyn[1], params[9]
    c, s = math.cos(yaw), math.sin(yaw)
    px, py = x + d * c, y + d * s
    if kind == 0:
        fx, fy = _vf_desired(path, end, ahead, params, dyn, state, px, py)
    else:
        fx, fy = _wp_desired(path, ahead, params, dyn, state, px, py)
    if state[_DONE]:
        return 0.0, 0.0
    if not math.isnan(params[12]):
        v, omega, state[_SIDE] = _steer(fx, fy, c, s, d, state[_SIDE], 1.0)
        # the yaw rate from which the firmware's deceleration (half of it: a margin for the
        # latency) stops the robot at the heading of F: sqrt(2 (alpha / 2) |e|), and never more
        # than the firmware's rotational velocity
        error = abs(math.atan2(-s * fx + c * fy, c * fx + s * fy))
        if state[_SIDE] != 0:  # in place, turning the shorter way or the side kept
            error = max(error, math.pi / 2) if error > 1e-9 else math.pi
        top = min(params[13], math.sqrt(ROT_ACCEL * error))
        if state[_SIDE] != 0:  # in place: at that rate; the ramp starts again from the corner speed
            v, omega = 0.0, top if omega > 0 else -top
            _retune(params, dyn, min(params[0], corner))
        else:
            if abs(omega) > top:
                scale = top / abs(omega)
                v, omega = v * scale, omega * scale
            _retune(params, dyn, math.hypot(fx, fy))
        return _saturate(v, omega, params[6], params[7], params[8])
    profiled = not math.isnan(corner) and corner < params[0]
    if profiled and c * fx + s * fy < 0.0:  # turning in place: at the corner speed's rate
        norm = math.hypot(fx, fy)
        if norm > corner:
            fx, fy = fx * corner / norm, fy * corner / norm
    v, omega, state[_SIDE] = _steer(fx, fy, c, s, d, state[_SIDE], params[5])
    if profiled and abs(omega) > corner / d:
        scale = corner / d / abs(omega)
        v, omega = v * scale, omega * scale
    return _saturate(v, omega, params[6], params[7], params[8])


CONTROL_DT = 0.05
"""The control period the profiled law's ramp assumes, s (`qlmujoco.simulate.CONTROL_HZ`, 20 Hz)."""


class _Follower:
    """What both controllers share: their parameters and state as arrays for the compiled
    `_follow`, which runs the controller's law for F, then `feedback_linearise` (keeping the
    in-place turn's side) and `wheel_commands` in one call per control period.

    ``turn_rate`` (rad/s) scales the in-place turns: F is turned towards at ``turn_rate * |F| /
    speed`` instead of ``|F| / lookahead`` (the same at the default, ``speed / lookahead``).

    ``corner_speed`` (m/s; None, the default: off) is for cruise speeds above what the firmware can
    turn at: the control point slows to it before every waypoint where the path turns and before
    the end, no faster than the firmware's deceleration (`CORNER_DECEL`) allows, braking
    `CORNER_LEAD` early (`turn_distances`, `_profile`); turns in place run at
    ``corner_speed / lookahead``, and no command yaws faster than that (speed and yaw rate scaled
    down together, the curvature kept). Without it, at the firmware's 100 deg/s^2 rotational
    limit the dissertation's law cannot follow a 0.5 m grid's corners above about 0.2 m/s.

    ``accel`` (m/s^2; None, the default: the dissertation's law above) switches on the **profiled
    law**, whose turns do not depend on the cruise speed: in-place turns at the firmware's
    rotational velocity `ROT_VEL_MAX` (or ``turn_rate``), no command yawing faster; a corner speed
    from the same limit (`firmware_corner_speed`, unless ``corner_speed`` is given) reached at
    ``accel`` before each turn and the end; along each straight a trapezoid, the speed rising by
    ``accel`` per second from the corner speed to the cruise speed (`_profile`, `trapezoid`); and
    lookahead and k_f retuned at each call to the speed commanded (`_retune`: the dissertation's
    0.10 m and 20 /m at corners and below 0.3 m/s)."""

    _KIND = 0

    def _init_follower(self, robot: DiffDrive, speed: float, lookahead: float, turn_rate: float | None,
                       k_f: float, arrival_radius: float, slow_radius: float, corner_speed: float | None,
                       accel: float | None = None, control_dt: float = CONTROL_DT) -> None:
        if turn_rate is not None and not (turn_rate > 0 and math.isfinite(turn_rate)):
            raise ValueError(f"turn_rate must be positive (None: speed / lookahead), got {turn_rate!r}")
        if corner_speed is not None and not (corner_speed > 0 and math.isfinite(corner_speed)):
            raise ValueError(f"corner_speed must be positive (None: no slowing for turns), got {corner_speed!r}")
        if accel is not None and not (accel > 0 and math.isfinite(accel)):
            raise ValueError(f"accel must be positive (None: the dissertation's law), got {accel!r}")
        if not (control_dt > 0 and math.isfinite(control_dt)):
            raise ValueError(f"control_dt must be positive, got {control_dt!r}")
        self.robot = robot
        self.speed = float(speed)
        self.lookahead = float(lookahead)
        self.arrival_radius = float(arrival_radius)
        self.accel = None if accel is None else float(accel)
        if accel is not None and corner_speed is None:
            corner_speed = firmware_corner_speed(self.lookahead, ROT_VEL_MAX if turn_rate is None else turn_rate)
        self.corner_speed = None if corner_speed is None else float(corner_speed)
        scale = 1.0 if turn_rate is None else float(turn_rate) * self.lookahead / self.speed
        firm = accel is not None
        self._params = np.array([self.speed, self.lookahead, float(k_f), self.arrival_radius, float(slow_radius),
                                 scale, 0.5 * robot.track, robot.wheel_radius, robot.max_wheel_speed,
                                 math.nan if corner_speed is None else float(corner_speed),
                                 float(accel) if firm else CORNER_DECEL, CORNER_LEAD,
                                 float(accel) if firm else math.nan,
                                 (ROT_VEL_MAX if turn_rate is None else float(turn_rate)) if firm else math.nan,
                                 heading_gain_limit(), float(control_dt)])
        self._dyn = np.zeros(3)
        self._state = np.zeros(3, dtype=np.int64)
        self._path = np.zeros((0, 5))
        self._end = np.zeros(2)
        self._ahead = np.zeros(1)
        self._reset_dyn()
        self.done = False

    def _reset_dyn(self) -> None:
        """The profiled law starts at the corner speed's gains; the dissertation's law keeps its own."""
        if self.accel is None:
            self._dyn[:] = (self.speed, self.lookahead, self._params[2])
        else:
            _retune(self._params, self._dyn, min(self.speed, self.corner_speed))

    @property
    def turn_rate(self) -> float:
        """The rate of in-place turns, rad/s: with the profiled law the firmware's (`ROT_VEL_MAX`)
        or ``turn_rate``; else ``turn_rate`` times (corner speed or speed) / speed / lookahead (the
        dissertation's law: speed / lookahead)."""
        if self.accel is not None:
            return float(self._params[13])
        speed = self.speed if self.corner_speed is None else min(self.speed, self.corner_speed)
        return float(self._params[5]) * speed / self.lookahead

    @property
    def current_lookahead(self) -> float:
        """The lookahead of the last call, m (the profiled law retunes it; else `lookahead`)."""
        return float(self._dyn[1])

    def _start(self, path: np.ndarray, waypoints: np.ndarray, index: int, done: bool) -> None:
        self._path = np.ascontiguousarray(path, dtype=np.float64)
        self._end = np.asarray(waypoints[-1], dtype=np.float64)
        self._ahead = turn_distances(waypoints)
        self._state[:] = (index, 0, int(done))
        self._reset_dyn()
        self.done = done

    def __call__(self, x: float, y: float, yaw: float) -> tuple[float, float]:
        """(left, right) wheel speeds in rad/s for axle centre (x, y) in m and heading yaw in rad."""
        out = _follow(self._KIND, self._path, self._end, self._ahead, self._params, self._dyn, self._state, float(x),
                      float(y), float(yaw))
        if self._state[_DONE]:
            self.done = True
        return out


class VectorFieldController(_Follower):
    """Follows the waypoint polyline with the distance-based vector field (`field_velocity`),
    evaluated at the control point and mapped to wheel speeds by `feedback_linearise`.

    Nearest point: a grid path revisits cells and reverses (A -> B -> A), so a global nearest-point
    search would jump ahead (the way back lies on the way out). The controller keeps a segment
    index ``k`` that only moves forward. Each call it looks at segment k and k + 1 only, and moves
    on to k + 1 when the control point has passed the end of segment k (its projection lies
    beyond B) or segment k + 1 is strictly closer (by 1 nm, so that the exactly coincident legs of a
    reversal never count), then looks again from there. On a reversal the two segments coincide, so the
    robot keeps segment k until the control point reaches B, then the tangent flips, F points
    back, and the robot turns in place and returns. At the vertex itself the tangent is the next
    segment's.

    End: on the last segment, within `SLOW_RADIUS` of the last waypoint (or past it), the field is
    replaced by the attractor ``F = v_r (p_end - p) / max(|p_end - p|, SLOW_RADIUS)``: full speed
    at the boundary (continuous with the field on the path), falling linearly to zero. `done`
    becomes True once the control point is within ``arrival_radius`` of the last waypoint while on
    the last segment (a path that ends where it started is not finished at its start); from then
    on the commands are zero. A one-waypoint path (no move) is done at once.

    Attributes (read-only after construction): robot, speed (m/s), lookahead (m), k_f (1/m),
    arrival_radius (m), slow_radius (m), turn_rate (rad/s, see `_Follower`). State: ``segment``
    (index k), ``done``.
    """

    _KIND = 0

    def __init__(self, robot: DiffDrive = PIONEER_3DX, speed: float = SPEED, lookahead: float = LOOKAHEAD,
                 k_f: float = K_F, arrival_radius: float = ARRIVAL_RADIUS, slow_radius: float = SLOW_RADIUS,
                 turn_rate: float | None = None, corner_speed: float | None = None, accel: float | None = None,
                 control_dt: float = CONTROL_DT):
        if not (speed > 0 and lookahead > 0 and k_f > 0 and arrival_radius > 0 and slow_radius > 0):
            raise ValueError("speed, lookahead, k_f, arrival_radius and slow_radius must be positive")
        self._init_follower(robot, speed, lookahead, turn_rate, k_f, arrival_radius, slow_radius, corner_speed,
                            accel, control_dt)
        self.k_f = float(k_f)
        self.slow_radius = float(slow_radius)

    @property
    def segment(self) -> int:
        """The index of the segment the controller follows."""
        return int(self._state[_INDEX])

    def reset(self, waypoints) -> None:
        """Start following ``waypoints`` ((m, 2) metres, e.g. ``Path.waypoints(grid_map)``)."""
        w = _clean_waypoints(waypoints)
        # Per segment: start (ax, ay), unit tangent (tx, ty), length L.
        d = w[1:] - w[:-1]
        length = np.array([math.hypot(dx, dy) for dx, dy in d.tolist()]).reshape(-1, 1)
        seg = np.hstack([w[:-1], d / length, length]) if len(d) else np.zeros((0, 5))
        # a path with no move: the robot already stands at its end
        self._start(seg, w, 0, len(w) == 1)

    def desired_velocity(self, px: float, py: float) -> tuple[float, float]:
        """Field velocity (m/s) at control point (px, py); advances the segment index and sets
        `done`. Called by `__call__`; exposed for tests and plots."""
        out = _vf_desired(self._path, self._end, self._ahead, self._params, self._dyn, self._state, float(px), float(py))
        if self._state[_DONE]:
            self.done = True
        return out


class WaypointController(_Follower):
    """The dissertation's go-to-waypoint law: the control point moves at ``speed`` straight at the
    current waypoint; within ``arrival_radius`` the next waypoint becomes current. Mapped to wheel
    speeds by `feedback_linearise` (no reversing: a waypoint behind the robot makes it turn in
    place). The first waypoint is the start cell, where the robot already stands, and is skipped.
    `done` once the last waypoint is reached; the commands are then zero.

    Attributes (read-only after construction): robot, speed (m/s), lookahead (m), arrival_radius
    (m), turn_rate (rad/s, see `_Follower`). State: ``index`` (current waypoint), ``done``.
    """

    _KIND = 1

    def __init__(self, robot: DiffDrive = PIONEER_3DX, speed: float = SPEED, lookahead: float = LOOKAHEAD,
                 arrival_radius: float = ARRIVAL_RADIUS, turn_rate: float | None = None,
                 corner_speed: float | None = None, accel: float | None = None, control_dt: float = CONTROL_DT):
        if not (speed > 0 and lookahead > 0 and arrival_radius > 0):
            raise ValueError("speed, lookahead and arrival_radius must be positive")
        self._init_follower(robot, speed, lookahead, turn_rate, K_F, arrival_radius, SLOW_RADIUS, corner_speed,
                            accel, control_dt)

    @property
    def index(self) -> int:
        """The index of the current waypoint."""
        return int(self._state[_INDEX])

    def reset(self, waypoints) -> None:
        """Start following ``waypoints`` ((m, 2) metres)."""
        w = _clean_waypoints(waypoints)
        # a path with no move: the robot already stands at its end
        self._start(w, w, 1 if len(w) > 1 else 0, len(w) == 1)

    def desired_velocity(self, px: float, py: float) -> tuple[float, float]:
        """Control-point velocity (m/s) at (px, py); advances the waypoint index and sets `done`."""
        out = _wp_desired(self._path, self._ahead, self._params, self._dyn, self._state, float(px), float(py))
        if self._state[_DONE]:
            self.done = True
        return out


@dataclass(frozen=True)
class Gains:
    """The path followers' parameters, as a record can carry them (`qlmujoco.batch`): the
    dissertation's values by default (section 2.2.2.2: 0.12 m/s, control point 10 cm ahead, 5 cm
    arrival radius; `K_F` measured here). ``k_f`` applies to the vector field only; ``turn_rate``
    None is the law's own in-place turn rate, speed / lookahead; ``corner_speed`` None: no slowing
    for turns; ``accel`` None: the dissertation's law, a number (m/s^2): the profiled law
    (`_Follower`).

    Attributes:
        speed: m/s. lookahead: m. k_f: 1/m. arrival_radius: m. turn_rate: rad/s or None.
        corner_speed: m/s or None. accel: m/s^2 or None.
    """

    speed: float = SPEED
    lookahead: float = LOOKAHEAD
    k_f: float = K_F
    arrival_radius: float = ARRIVAL_RADIUS
    turn_rate: float | None = None
    corner_speed: float | None = None
    accel: float | None = None

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if value is None and f.name in ("turn_rate", "corner_speed", "accel"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
                raise ValueError(f"Gains.{f.name} must be a positive finite number, got {value!r}")

    def controller(self, kind: str, robot: DiffDrive = PIONEER_3DX):
        """A fresh ``"vector_field"`` or ``"waypoint"`` controller with these gains."""
        if kind == "vector_field":
            return VectorFieldController(robot, self.speed, self.lookahead, self.k_f, self.arrival_radius,
                                         turn_rate=self.turn_rate, corner_speed=self.corner_speed, accel=self.accel)
        if kind == "waypoint":
            return WaypointController(robot, self.speed, self.lookahead, self.arrival_radius, turn_rate=self.turn_rate,
                                      corner_speed=self.corner_speed, accel=self.accel)
        raise ValueError(f"unknown controller {kind!r}; choose from ['vector_field', 'waypoint']")


def simulate_unicycle(controller, waypoints, start: tuple[float, float, float], *, robot: DiffDrive = PIONEER_3DX,
                      control_dt: float = 0.02, substeps: int = 10, time_limit: float = 120.0) -> np.ndarray:
    """Kinematic closed loop without physics: the wheels track their commands exactly.

    Integrates x_dot = v cos(yaw), y_dot = v sin(yaw), yaw_dot = omega (Euler, ``substeps`` per
    control period of ``control_dt`` s) from ``start`` = (x m, y m, yaw rad) until the controller
    is done or ``time_limit`` s pass. Returns float64 (n, 4): time, x, y, yaw at each control step.
    A reference for the MuJoCo runs and for tests.
    """
    controller.reset(waypoints)
    x, y, yaw = map(float, start)
    h = control_dt / substeps
    rows = [(0.0, x, y, yaw)]
    t = 0.0
    while t < time_limit:
        left, right = controller(x, y, yaw)
        if controller.done:
            break
        v, omega = robot.body_speeds(left, right)
        for _ in range(substeps):
            x += h * v * math.cos(yaw)
            y += h * v * math.sin(yaw)
            yaw += h * omega
        t += control_dt
        rows.append((t, x, y, yaw))
    return np.array(rows)
