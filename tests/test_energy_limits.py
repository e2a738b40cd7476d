"""Every sign-dependent branch and clamp of the energy model in each direction, through its public
functions, against values worked by hand from the DC-motor equations of `qlmujoco.energy`'s
docstring on a drive train with round numbers: driving and braking in all four quadrants of
(torque, speed), the battery clamp without and with regenerative braking, the per-wheel clip of
the mechanical energy, and the applied-torque correction at both ends of the force range."""

import math
from dataclasses import replace

import numpy as np
import pytest

from qlmujoco.energy import DriveTrain, applied_torque, motor_current, run_energy, wheel_power

ROUND = DriveTrain(torque_constant=0.5, armature_resistance=2.0, gear_ratio=10.0, gearbox_efficiency=0.8,
                   driver_efficiency=0.5, electronics_power=3.0, no_load_current=0.0)  # the load's equations alone
REGEN = replace(ROUND, regenerative_braking=True)

# (torque N m, speed rad/s) -> (current A, mechanical W, battery W without regen, battery W with regen)
# driving: tau_m = tau / (G eta_g) = 2 / 8 = 0.25 N m, i = 0.5 A, terminal = k i G w + R i^2 = 7.5 + 0.5 = 8 W
# braking: tau_m = eta_g tau / G = 0.16 N m, i = 0.32 A, terminal = -4.8 + 0.2048 = -4.5952 W (generating)
QUADRANTS = {
    "driving forwards": ((2.0, 3.0), (0.5, 6.0, 16.0, 16.0)),
    "driving backwards": ((-2.0, -3.0), (-0.5, 6.0, 16.0, 16.0)),
    "braking forwards": ((-2.0, 3.0), (-0.32, -6.0, 0.0, -4.5952 * 0.5)),
    "braking backwards": ((2.0, -3.0), (0.32, -6.0, 0.0, -4.5952 * 0.5)),
    # braking slowly: the copper loss (0.2048 W) outweighs the 0.016 W generated, so the battery pays
    "braking slowly": ((2.0, -0.01), (0.32, -0.02, 0.1888 / 0.5, 0.1888 / 0.5)),
    "stalled": ((2.0, 0.0), (0.5, 0.0, 0.5 / 0.5, 0.5 / 0.5)),
}


@pytest.mark.parametrize("case", list(QUADRANTS))
def test_current_and_power_in_every_quadrant(case):
    (tau, w), (current, mech, battery, regen) = QUADRANTS[case]
    assert float(motor_current(tau, w, ROUND)) == pytest.approx(current, rel=1e-12)
    m, b = wheel_power(tau, w, ROUND)
    assert float(m) == pytest.approx(mech, rel=1e-12) and float(b) == pytest.approx(battery, rel=1e-12, abs=1e-15)
    assert float(wheel_power(tau, w, REGEN)[1]) == pytest.approx(regen, rel=1e-12)


def test_the_mechanical_energy_is_clipped_per_wheel_and_per_step():
    # two steps of 0.1 s, two wheels: wheel powers (6, -6) then (6, -6): the braking wheel pays nothing back
    torque = np.array([[2.0, -2.0], [2.0, 2.0]])
    speed = np.array([[3.0, 3.0], [3.0, -3.0]])
    e = run_energy(torque, speed, dt=0.1, duration=0.2, drive_train=ROUND)
    assert e.mechanical == pytest.approx(1.2)  # (6 + 0 + 6 + 0) W x 0.1 s, not 0
    assert e.motor == pytest.approx(3.2)  # (16 + 0 + 16 + 0) W x 0.1 s
    assert e.battery == pytest.approx(3.2 + 3.0 * 0.2)  # plus the electronics for the whole run
    assert e.mean_power == pytest.approx((3.2 + 0.6) / 0.2)
    regen = run_energy(torque, speed, dt=0.1, duration=0.2, drive_train=REGEN)
    assert regen.motor == pytest.approx((16 - 2.2976 + 16 - 2.2976) * 0.1)
    assert regen.mechanical == pytest.approx(1.2)  # the clip does not depend on regeneration
    assert math.isnan(run_energy(torque, speed, dt=0.1, duration=0.0, drive_train=ROUND).mean_power)


def test_the_applied_torque_is_corrected_inside_the_force_range_and_not_at_either_end():
    # kv = 2 N m s/rad and a step that raised the speed by 0.5 rad/s: the applied torque is 1 N m below the
    # reported one, except where the force sits at an end of the range (-5, 5), where it is applied as reported
    force = np.array([-5.0, -1.0, 1.0, 5.0, -6.0, 6.0])
    got = applied_torque(force, np.zeros(6), np.full(6, 0.5), 2.0, (-5.0, 5.0))
    np.testing.assert_allclose(got, [-5.0, -2.0, 0.0, 5.0, -6.0, 6.0])
    # slowing down (the speed fell): the correction has the other sign
    got = applied_torque(np.array([-1.0, 1.0]), np.full(2, 0.5), np.zeros(2), 2.0, (-5.0, 5.0))
    np.testing.assert_allclose(got, [0.0, 2.0])
