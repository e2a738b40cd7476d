"""The drive-train energy model: hand checks against the motor equations and the physics."""

import math

import mujoco
import numpy as np
import pytest

from qlmujoco import Pose, parse_map, path_from_actions
from qlmujoco.energy import (
    CASTER_LOAD,
    PIONEER_DRIVE_TRAIN,
    WHEEL_LOAD,
    PIONEER_FRICTION,
    DriveTrain,
    Friction,
    applied_torque,
    motor_current,
    run_energy,
    wheel_power,
)
from qlmujoco.robot import PIONEER_3DX
from qlmujoco.scene import ROBOT_DIR, ROBOT_XML, compile_scene
from qlmujoco.drive import DriveLoop
from qlmujoco.simulate import simulate as _simulate

STRIP = parse_map("..........\n.........1\n..........\n", name="strip")
R = PIONEER_3DX.wheel_radius
DT = PIONEER_DRIVE_TRAIN


class Constant:
    """Fixed wheel speeds (rad/s) for ``until`` s, then ``after``; never finishes."""

    done = False

    def __init__(self, left=0.0, right=0.0, until=math.inf, after=(0.0, 0.0), control_dt=0.05):
        self.cmd, self.until, self.after, self.dt = (left, right), until, after, control_dt

    def reset(self, waypoints):
        self.t = 0.0

    def __call__(self, x, y, yaw):
        self.t += self.dt
        return self.cmd if self.t <= self.until + 1e-9 else self.after


@pytest.fixture(scope="module")
def strip_model():
    return compile_scene(STRIP)


def simulate(*args, **kw):
    """The drive train alone: the commands reach the wheels directly (no firmware ramps)."""
    return _simulate(*args, drive_loop=DriveLoop.ideal(), **kw)


def still_path():
    return path_from_actions(STRIP, Pose(1, 0, 1), [0, 0])


def expected_wheel_battery_power(torque, speed, d: DriveTrain = DT) -> float:
    """The motor equations written out once more, for one driving wheel (torque * speed > 0,
    turning faster than the drag's smoothing): the load through the gearbox, plus the no-load
    current."""
    motor_torque = torque / (d.gear_ratio * d.gearbox_efficiency)
    current = motor_torque / d.torque_constant + d.no_load_current + d.viscous_drag * d.gear_ratio * speed / d.torque_constant
    back_emf = d.torque_constant * d.gear_ratio * speed
    return (back_emf * current + d.armature_resistance * current**2) / d.driver_efficiency


# --- the equations, on numbers -----------------------------------------------------------------


def test_motor_power_by_hand():
    d = DriveTrain(torque_constant=0.02, armature_resistance=1.0, gear_ratio=40.0, gearbox_efficiency=0.5,
                   driver_efficiency=0.8, electronics_power=0.0, no_load_current=0.0)
    # Driving: 0.4 N m at 2 rad/s. Motor torque 0.4 / (40 * 0.5) = 0.02 N m, 1 A, 80 rad/s:
    # back-EMF 1.6 V, terminal power 1.6 W + 1 W copper, 3.25 W from the battery.
    assert motor_current(0.4, 2.0, d) == pytest.approx(1.0)
    mech, batt = wheel_power(0.4, 2.0, d)
    assert mech == pytest.approx(0.8) and batt == pytest.approx(2.6 / 0.8)
    # Braking: -0.4 N m at 2 rad/s; the gearbox loss helps: motor torque -0.4 * 0.5 / 40 = -0.005
    # N m, -0.25 A; terminal power -0.4 W + 0.0625 W = -0.3375 W: generated, so nothing drawn ...
    assert motor_current(-0.4, 2.0, d) == pytest.approx(-0.25)
    assert wheel_power(-0.4, 2.0, d)[1] == pytest.approx(0.0)
    # ... and with regenerative braking 0.8 of it comes back.
    regen = DriveTrain(**{**d.__dict__, "regenerative_braking": True})
    assert wheel_power(-0.4, 2.0, regen)[1] == pytest.approx(-0.3375 * 0.8)
    # Holding a torque at standstill costs only copper: 1 A through 1 ohm.
    assert wheel_power(0.4, 0.0, d)[1] == pytest.approx(1.0 / 0.8)
    # A no-load current of 0.5 A and a viscous drag of 1e-4 N m s/rad at the motor: driving at
    # 2 rad/s (80 rad/s at the motor) the motor supplies 0.02 + 0.5 * 0.02 + 1e-4 * 80 = 0.038 N m,
    # 1.9 A: 3.04 W back-EMF power + 3.61 W copper, 8.3125 W drawn; braking, the drag helps:
    # -0.005 + 0.018 = 0.013 N m, 0.65 A, drawn 1.04 + 0.4225 W / 0.8. At rest: no drag.
    dragged = DriveTrain(**{**d.__dict__, "no_load_current": 0.5, "viscous_drag": 1e-4})
    assert motor_current(0.4, 2.0, dragged) == pytest.approx(1.9)
    assert wheel_power(0.4, 2.0, dragged)[1] == pytest.approx((3.04 + 3.61) / 0.8)
    assert motor_current(-0.4, 2.0, dragged) == pytest.approx(0.65)
    assert wheel_power(-0.4, 2.0, dragged)[1] == pytest.approx((1.04 + 0.4225) / 0.8)
    assert motor_current(0.4, 0.0, dragged) == pytest.approx(1.0)


def test_mechanical_energy_is_clipped_per_wheel_and_per_step():
    # Left wheel drives (+1 W), right wheel brakes (-1 W) at the same time: summed first, the
    # braking would pay for the driving and the work would be 0.
    torque = np.array([[1.0, -1.0], [1.0, -1.0]])
    speed = np.ones((2, 2))
    e = run_energy(torque, speed, dt=0.5, duration=1.0, drive_train=DT)
    assert e.mechanical == pytest.approx(1.0)
    # A braking step (-2 W on both) after a driving step (+1 W on both) does not cancel it.
    e = run_energy(np.array([[1.0, 1.0], [-2.0, -2.0]]), np.ones((2, 2)), dt=1.0, duration=2.0, drive_train=DT)
    assert e.mechanical == pytest.approx(2.0)
    assert e.battery == pytest.approx(e.motor + 2.0 * DT.electronics_power)
    assert e.mean_power == pytest.approx(e.battery / 2.0)


def test_bad_drive_train_parameters_are_refused():
    for bad in (dict(gear_ratio=0), dict(gearbox_efficiency=1.5), dict(driver_efficiency=0),
                dict(torque_constant=math.nan), dict(electronics_power=-1), dict(regenerative_braking="yes")):
        with pytest.raises(ValueError, match=next(iter(bad))):
            DriveTrain(**bad)
    with pytest.raises(ValueError, match="tyre_torsional"):
        Friction(tyre_torsional=-0.1)
    with pytest.raises(ValueError, match="friction"):
        compile_scene(STRIP, friction={"tyre_torsional": 0.01})
    with pytest.raises(ValueError, match="drive_train"):
        simulate(STRIP, still_path(), Constant(), drive_train=0.9)


# --- in MuJoCo ---------------------------------------------------------------------------------


def test_standing_still_costs_the_electronics_draw(strip_model):
    r = simulate(STRIP, still_path(), Constant(), model=strip_model, time_limit=10.0)
    assert r.time == pytest.approx(10.0)
    assert r.motor_energy < 1e-3 and r.mechanical_energy < 1e-4
    assert r.battery_energy == pytest.approx(DT.electronics_power * 10.0, abs=1e-3)
    assert r.mean_power == pytest.approx(DT.electronics_power, abs=1e-4)


def test_one_metre_straight_costs_what_the_equations_give(strip_model):
    # Two runs at 0.12 m/s that differ by 1 m of cruising: the start-up cancels in the difference.
    w = 0.12 / R
    short = simulate(STRIP, still_path(), Constant(w, w), model=strip_model, time_limit=4.0)
    long = simulate(STRIP, still_path(), Constant(w, w), model=strip_model, time_limit=4.0 + 1.0 / 0.12)
    extra_time = long.time - short.time
    assert long.distance - short.distance == pytest.approx(1.0, rel=0.02)
    # Cruise torque per wheel, from the friction parameters: the hinge's rolling resistance plus
    # half the caster's (its coefficient times its load, carried through the wheel radius).
    fr = Friction()
    torque = fr.rolling_resistance * WHEEL_LOAD * R + 0.5 * fr.caster_rolling_resistance * CASTER_LOAD * R
    speed = w - torque / 10.0  # the velocity servo (kv = 10 N m s/rad) runs slow by torque / kv
    motor = 2 * expected_wheel_battery_power(torque, speed) * extra_time
    assert long.motor_energy - short.motor_energy == pytest.approx(motor, rel=0.02)
    assert long.mechanical_energy - short.mechanical_energy == pytest.approx(2 * torque * speed * extra_time, rel=0.02)
    assert long.battery_energy - short.battery_energy == pytest.approx(motor + DT.electronics_power * extra_time,
                                                                       rel=0.02)


def test_a_braking_phase_does_not_pay_back(strip_model):
    # 1 m/s for 1 s, then a stop command: the servo brakes the robot's kinetic energy away. Counted
    # net, the braking would cancel the work of the speed-up and leave only the friction work.
    w = 1.0 / R
    r = simulate(STRIP, still_path(), Constant(w, w, until=1.0), model=strip_model, time_limit=3.0)
    assert r.v.max() > 0.95 and abs(r.v[-1]) < 1e-3
    m = strip_model
    dofs = [m.jnt_dofadr[m.joint(n).id] for n in ("left_wheel", "right_wheel")]
    spin = 2 * (m.body("left_wheel").inertia[1] + m.dof_armature[dofs[0]])
    kinetic = 0.5 * m.body_subtreemass[m.body("chassis").id] * r.v.max() ** 2 + 0.5 * spin * (r.v.max() / R) ** 2
    fr = Friction()
    friction_work = (2 * fr.wheel_frictionloss(R) / R + fr.caster_rolling_resistance * CASTER_LOAD) * r.distance
    assert r.mechanical_energy == pytest.approx(kinetic + friction_work, rel=0.08)
    assert r.mechanical_energy > friction_work + 0.9 * kinetic
    # With regenerative braking the battery gets part of it back; without, it does not.
    regen = simulate(STRIP, still_path(), Constant(w, w, until=1.0), model=strip_model, time_limit=3.0,
                     drive_train=DriveTrain(regenerative_braking=True))
    assert regen.motor_energy < r.motor_energy - 0.1 * kinetic
    assert regen.mechanical_energy == pytest.approx(r.mechanical_energy)


def test_static_loads_match_the_contact_forces(strip_model):
    data = mujoco.MjData(strip_model)
    mujoco.mj_step(strip_model, data, 400)
    normal = {}
    for i in range(data.ncon):
        f = np.zeros(6)
        mujoco.mj_contactForce(strip_model, data, i, f)
        names = {strip_model.geom(g).name for g in data.contact[i].geom}
        normal[(names - {"floor"}).pop()] = f[0]
    assert normal["left_wheel_collision"] == pytest.approx(WHEEL_LOAD, rel=0.01)
    assert normal["right_wheel_collision"] == pytest.approx(WHEEL_LOAD, rel=0.01)
    assert normal["caster_collision"] == pytest.approx(CASTER_LOAD, rel=0.01)


_BARE_WHEEL = """<mujoco><option timestep="{dt}" integrator="{integrator}" gravity="0 0 0"/>
<worldbody><body><joint name="j" type="hinge" axis="0 1 0" armature="0.01"/>
<geom type="sphere" size="0.1" mass="0.5" contype="0" conaffinity="0"/></body></worldbody>
<actuator><velocity joint="j" kv="10" forcerange="-2 2"/></actuator></mujoco>"""


@pytest.mark.parametrize("integrator", ["implicitfast", "implicit", "Euler"])
@pytest.mark.parametrize("ctrl", [0.05, 0.15, 12.0])  # 0.5 N m, 1.5 N m, and clamped at 2 N m
def test_applied_torque_is_what_the_wheel_feels(integrator, ctrl):
    # A frictionless wheel alone: the torque applied over a step is exactly its inertia times the
    # speed change / dt. MuJoCo reports the start-of-step force; implicit integrators apply less.
    from qlmujoco.simulate import servo_damping

    m = mujoco.MjModel.from_xml_string(_BARE_WHEEL.format(dt=0.01, integrator=integrator))
    d = mujoco.MjData(m)
    inertia = np.zeros((1, 1))
    mujoco.mj_forward(m, d)
    mujoco.mj_fullM(m, d, inertia)
    damping, limits = servo_damping(m, [0])
    d.ctrl[0] = ctrl
    misreported = 0.0
    for _ in range(5):
        before = d.qvel.copy()
        mujoco.mj_step(m, d)
        felt = inertia[0, 0] * (d.qvel[0] - before[0]) / m.opt.timestep
        torque = applied_torque(d.actuator_force[:1], before, d.qvel.copy(), damping, limits)
        assert torque[0] == pytest.approx(felt, rel=1e-9, abs=1e-12)
        misreported = max(misreported, abs(d.actuator_force[0] - felt))
    # The reported force is the applied one only for Euler, or when it is clamped.
    assert (misreported > 0.1) == (integrator != "Euler" and ctrl < 0.2)


def test_energy_does_not_depend_on_the_time_step():
    # The drive train's energy of a turn in place and a cell, from the torque the integrator
    # applied: the same at 2.5 ms and 10 ms within 3 % (with the reported force the copper loss
    # of a turn grew by 20 % from 1.25 to 10 ms).
    from qlmujoco.studies.manoeuvres import _grid, run

    m = compile_scene(_grid((0, 0)))
    out = {}
    for dt in (0.0025, 0.01):
        m.opt.timestep = dt
        out[dt] = run(Pose(2, 1, 0), [1, 0, 0], "vector_field", m)
    for key in ("motor_energy", "mechanical_energy", "time", "effort"):
        assert out[0.01][key] == pytest.approx(out[0.0025][key], rel=0.03), key


def test_friction_reaches_the_model():
    default = compile_scene(STRIP)
    fr = Friction(rolling_resistance=0.03, tyre_torsional=0.02, caster_rolling_resistance=0.05, caster_torsional=0.0)
    m = compile_scene(STRIP, friction=fr)
    wheel, caster = m.geom("left_wheel_collision").id, m.geom("caster_collision").id
    # The hinge carries the wheel's rolling resistance and half the caster's.
    hinge = 0.03 * WHEEL_LOAD * R + 0.5 * 0.05 * CASTER_LOAD * R
    assert m.dof_frictionloss[m.jnt_dofadr[m.joint("left_wheel").id]] == pytest.approx(hinge)
    assert m.geom_condim[wheel] == 3  # no torsional friction at the contacts
    assert m.geom_condim[caster] == 1  # the caster rolls: no friction at its contact
    scrub = m.tendon("tyre_scrub").id
    # Turning in place the caster rolls 0.20 m from the axle; the hinge shares cover 0.165 m of it.
    assert m.tendon_frictionloss[scrub] == pytest.approx(2 * 0.02 * WHEEL_LOAD + 0.05 * CASTER_LOAD * (0.20 - 0.165))
    # The defaults are the values written in pioneer3dx.xml.
    robot = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    for name in ("left_wheel_collision", "caster_collision"):
        np.testing.assert_allclose(robot.geom(name).friction, default.geom(name).friction)
        assert robot.geom(name).condim == default.geom(name).condim
    np.testing.assert_allclose(robot.dof_frictionloss, default.dof_frictionloss[-robot.nv:], rtol=1e-3)
    assert robot.tendon_frictionloss[0] == pytest.approx(default.tendon_frictionloss[0], rel=1e-3)
    assert robot.tendon_frictionloss[0] == pytest.approx(PIONEER_FRICTION.tendon_frictionloss(), rel=1e-3)


def test_the_scrub_tendon_measures_the_yaw_angle():
    # Rolling without slip the robot yaws by r (dq_R - dq_L) / track: the tendon's length must be
    # that angle, so its friction (N m of yaw moment) costs what the scrub costs per radian.
    m = mujoco.MjModel.from_xml_path(str(ROBOT_XML))
    t = m.tendon("tyre_scrub").id
    coef = {m.joint(int(m.wrap_objid[m.tendon_adr[t] + k])).name: m.wrap_prm[m.tendon_adr[t] + k]
            for k in range(m.tendon_num[t])}
    ratio = PIONEER_3DX.wheel_radius / PIONEER_3DX.track
    assert coef == pytest.approx({"left_wheel": -ratio, "right_wheel": ratio})


def _readme_cost(controller: str, manoeuvre: str) -> dict[str, float]:
    """A row of the table in models/pioneer3dx/README.md "What a manoeuvre costs"."""
    for line in (ROBOT_DIR / "README.md").read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if cells[:2] == [controller, manoeuvre]:
            return dict(zip(("time", "effort", "mechanical", "motor", "battery"), map(float, cells[2:7])))
    raise AssertionError(f"no row {controller} / {manoeuvre} in the model README")


def test_a_turn_in_place_costs_more_than_standing_still_and_what_the_readme_says():
    from qlmujoco.studies.manoeuvres import manoeuvre_costs

    costs = manoeuvre_costs(cells=4)
    for controller in ("vector_field", "waypoint"):
        turn = costs[controller]["90-degree turn in place"]
        assert turn["battery_energy"] > DT.electronics_power * turn["time"] + 2.0  # motors: > 2 J more
        readme = _readme_cost(controller, "90-degree turn in place")
        assert turn["battery_energy"] == pytest.approx(readme["battery"], abs=0.1)
        assert turn["motor_energy"] == pytest.approx(readme["motor"], abs=0.01)
        assert turn["time"] == pytest.approx(readme["time"], abs=0.005)


def test_tyre_scrub_costs_its_torque_times_the_angle(strip_model):
    # Spinning at a steady 1.2 rad/s the motors work against the yaw-resisting torque of the two
    # tyres' and the caster's torsional friction, the caster's rolling resistance on its 0.2 m
    # circle and the wheels' rolling resistance (each wheel turns track / 2 / r radians per radian
    # of yaw): the physical sum, whatever the model's split between hinges and tendon.
    fr = Friction()
    yaw_torque = (2 * fr.tyre_torsional * WHEEL_LOAD + fr.caster_torsional * CASTER_LOAD
                  + fr.caster_rolling_resistance * CASTER_LOAD * 0.2
                  + 2 * fr.wheel_frictionloss(R) * PIONEER_3DX.track / 2 / R)
    w = 1.2 * PIONEER_3DX.track / 2 / R
    short = simulate(STRIP, still_path(), Constant(-w, w), model=strip_model, time_limit=2.0)
    long = simulate(STRIP, still_path(), Constant(-w, w), model=strip_model, time_limit=4.0)
    angle = long.yaw[-1] - short.yaw[-1]
    assert angle == pytest.approx(2.0 * 1.2, rel=0.04)  # the servos hold the rate within 4 %
    assert long.mechanical_energy - short.mechanical_energy == pytest.approx(yaw_torque * angle, rel=0.08)
    # Without scrub the same spin costs only the rolling resistance of the wheels and the caster.
    smooth = compile_scene(STRIP, friction=Friction(tyre_torsional=0.0, caster_torsional=0.0))
    a = simulate(STRIP, still_path(), Constant(-w, w), model=smooth, time_limit=2.0)
    b = simulate(STRIP, still_path(), Constant(-w, w), model=smooth, time_limit=4.0)
    assert b.mechanical_energy - a.mechanical_energy < 0.4 * (long.mechanical_energy - short.mechanical_energy)


# --- the gearmotors' drag and the published motion power -----------------------------------------


@pytest.mark.parametrize("speed", [0.2, 0.5, 0.9])
def test_straight_line_motion_power_matches_the_published_measurement(speed):
    # Mei, Lu, Hu and Lee's fit on a real Pioneer 3-DX: 0.29 + 7.4 v W. The model's drag is fitted
    # to that line (models/pioneer3dx/fit_drag.py), but the model is a line of its own,
    # 0.218 + 7.506 v W: its intercept is the copper loss of the no-load current, 0.07 W short of
    # the published 0.29 (3 % at 0.2 m/s, 0.5 % at 0.5). 5 % holds that and fails a lost drag
    # (4 times too little), a drag through the gearbox efficiency (+25 %) or a wrong gear ratio.
    from qlmujoco.energy import published_motion_power
    from qlmujoco.simulate import straight_line_power

    run = straight_line_power(speed)
    assert run.body_speed == pytest.approx(speed, rel=0.01)
    assert run.motion_power == pytest.approx(float(published_motion_power(speed)), rel=0.05)


@pytest.mark.parametrize("speed", [0.12, 0.6, 1.0])
def test_straight_driving_costs_the_rolling_resistance_at_any_speed(speed):
    # The wheels' mechanical power is the rolling resistance force times the speed: the caster
    # rolls (a frictionless sphere with its rolling resistance in the hinges), so nothing else
    # takes power. With the caster as a sliding sphere the chassis pitched above 0.35 m/s and the
    # wheel torque swung by +-0.12 N m from step to step: 38 % more power at 0.5 m/s.
    from qlmujoco.simulate import straight_line_power

    fr = PIONEER_FRICTION
    force = 2 * fr.rolling_resistance * WHEEL_LOAD + fr.caster_rolling_resistance * CASTER_LOAD
    run = straight_line_power(speed)
    assert run.mechanical_power == pytest.approx(force * run.body_speed, rel=0.01)


_DRAG_WHEEL = """<mujoco><option timestep="0.01" integrator="implicitfast" gravity="0 0 0"/>
<worldbody><body><joint name="j" type="hinge" axis="0 1 0" armature="0.01" damping="0.04"/>
<geom type="sphere" size="0.1" mass="0.5" contype="0" conaffinity="0"/></body></worldbody>
<actuator><velocity joint="j" kv="10" forcerange="-2 2"/></actuator></mujoco>"""


@pytest.mark.parametrize("wheel_speed", [0.0, 1.23, 10.0])
def test_the_drag_costs_its_hand_value_on_a_bare_wheel(wheel_speed):
    # A wheel alone with a hinge damping of 0.04 N m s/rad, held at a speed by its servo for 2 s. The
    # gearmotor's no-load current i_0 flows on top of the load current whenever the wheel turns:
    # each second the battery pays (k_t i_0 w_m + R (2 i_load i_0 + i_0^2)) / eta_d more. At rest it
    # pays nothing more (a drag charged at zero speed, or through the gearbox efficiency, or at
    # the wheel instead of the motor shaft would each fail).
    from qlmujoco.simulate import servo_damping

    m = mujoco.MjModel.from_xml_string(_DRAG_WHEEL)
    d = mujoco.MjData(m)
    damping, limits = servo_damping(m, [0])
    d.ctrl[0] = wheel_speed
    mujoco.mj_step(m, d, 100)  # settle
    torques, speeds = [], []
    for _ in range(200):
        before = d.qvel.copy()
        mujoco.mj_step(m, d)
        torques.append(applied_torque(d.actuator_force[:1], before, d.qvel.copy(), damping, limits))
        speeds.append(d.qvel.copy())
    torque, speed = np.array(torques), np.array(speeds)
    no_drag = DriveTrain(no_load_current=0.0)
    extra = run_energy(torque, speed, 0.01, 2.0, DT).motor - run_energy(torque, speed, 0.01, 2.0, no_drag).motor
    g, kt, i0 = DT.gear_ratio, DT.torque_constant, DT.no_load_current
    if wheel_speed == 0.0:
        assert extra == pytest.approx(0.0, abs=1e-9)
        return
    w = float(speed.mean())
    assert w == pytest.approx(wheel_speed * 10.0 / 10.04, rel=1e-6)  # the servo (kv 10) against the damping
    load = 0.04 * w / (g * DT.gearbox_efficiency * kt)  # the damping's current, A
    hand = (kt * i0 * g * w + DT.armature_resistance * (2 * load * i0 + i0**2)) / DT.driver_efficiency * 2.0
    assert extra == pytest.approx(hand, rel=1e-6)


def test_scrub_on_arcs_can_be_left_out():
    # arc_scrub = 0: the tyre scrub is charged only while a wheel stands or runs backwards. On an
    # arc (left 1.0, right 1.6 rad/s: radius 0.72 m, wider than the 0.165 m half-track) the wheels
    # then feel only the hinges' rolling resistance (and the caster's small yaw share in the
    # tendon); with the full scrub the tendon pushes the outer wheel back and the inner one forward
    # with 0.2955 x 0.789 N m, more than its rolling resistance, so the inner servo brakes (work
    # not counted) and the outer one does the rest. A spin in place costs the same either way.
    fr = PIONEER_FRICTION
    hinge, lever = fr.hinge_frictionloss(R), R / PIONEER_3DX.track
    arc, spin = {}, {}
    w = 1.2 * PIONEER_3DX.track / 2 / R
    for share in (1.0, 0.0):
        model = compile_scene(STRIP, friction=Friction(arc_scrub=share))
        a = [simulate(STRIP, still_path(), Constant(1.0, 1.6), model=model, time_limit=t) for t in (1.0, 3.0)]
        arc[share] = (a[1].mechanical_energy - a[0].mechanical_energy, a[1].yaw[-1] - a[0].yaw[-1])
        s = [simulate(STRIP, still_path(), Constant(-w, w), model=model, time_limit=t) for t in (1.0, 3.0)]
        spin[share] = s[1].mechanical_energy - s[0].mechanical_energy
        assert model.tendon_frictionloss[0] == pytest.approx(fr.tendon_frictionloss())  # restored after each run
    assert arc[0.0][0] == pytest.approx(hinge * 2.6 * 2.0 + fr.caster_yaw_torque() * arc[0.0][1], rel=0.02)
    assert arc[1.0][0] == pytest.approx((hinge + lever * fr.tendon_frictionloss()) * 1.6 * 2.0, rel=0.03)
    assert spin[0.0] == pytest.approx(spin[1.0], rel=1e-6)
    with pytest.raises(ValueError, match="arc_scrub"):
        Friction(arc_scrub=1.5)
