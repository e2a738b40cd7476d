"""`fit_drag` (the script beside the robot model that fitted the gearmotors' drag) on synthetic
samples whose no-load current and viscous drag are known (issue 26, the mutation run).

The samples are constant wheel torques and speeds; the battery power they draw is written out
here from the drive-train equations (motor torque = load through the gearbox + Coulomb drag
k_t i_0 + viscous drag b G w; current = motor torque / k_t; terminal power = k_t I G w + R I^2,
drawn through the driver's efficiency), and `fit` is pointed at that power instead of the
published line."""

import importlib.util

import numpy as np
import pytest

from qlmujoco.energy import DRAG_SMOOTHING, PIONEER_DRIVE_TRAIN as D
from qlmujoco.scene import ROBOT_DIR


@pytest.fixture(scope="module")
def fit_drag():
    spec = importlib.util.spec_from_file_location("fit_drag", ROBOT_DIR / "fit_drag.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


WHEEL_RADIUS = 0.0975
LOADS = {0.2: (0.15, 0.25), 0.5: (0.3, 0.2), 0.9: (0.45, 0.5)}
"""speed m/s: the two wheels' constant torques, N m (uneven on purpose)."""


def samples(n_steps=40, dt=0.01):
    out = {}
    for v, (t_left, t_right) in LOADS.items():
        w = v / WHEEL_RADIUS
        torque = np.tile([t_left, t_right], (n_steps, 1))
        out[v] = (torque, np.full((n_steps, 2), w), dt)
    return out


def hand_power(no_load_current, viscous_drag) -> np.ndarray:
    """Battery power of both motors at each speed of `LOADS`, W, by the equations of the module doc."""
    g, eta, kt = D.gear_ratio, D.gearbox_efficiency, D.torque_constant
    out = []
    for v, loads in LOADS.items():
        w = v / WHEEL_RADIUS
        assert w / DRAG_SMOOTHING >= 1  # the Coulomb term at its full value
        total = 0.0
        for tau in loads:
            motor_torque = tau / (g * eta) + kt * no_load_current + viscous_drag * g * w
            current = motor_torque / kt
            total += max(kt * current * g * w + D.armature_resistance * current**2, 0) / D.driver_efficiency
        out.append(total)
    return np.array(out)


def test_motion_power_is_the_drive_trains_battery_power(fit_drag):
    for i0, b in ((0.0, 0.0), (0.3, 0.0), (0.0, 2e-5), (0.25, 1e-5)):
        np.testing.assert_allclose(fit_drag.motion_power(samples(), i0, b), hand_power(i0, b), rtol=1e-12)
    # the drag raises the power: a dropped term would leave them equal
    assert (hand_power(0.25, 1e-5) > hand_power(0.0, 0.0)).all()


@pytest.mark.parametrize("i0, b", [(0.3137, 1.7e-5), (0.0712, 0.0)])
def test_fit_recovers_a_known_no_load_current_and_drag(fit_drag, monkeypatch, i0, b):
    speeds = np.array(list(LOADS))
    monkeypatch.setattr(fit_drag, "published_motion_power",
                        lambda v: hand_power(i0, b)[np.searchsorted(speeds, v)])
    got_i0, got_b = fit_drag.fit(samples())
    # a 21-point grid over [0, 1] A and [0, 5e-5] N m s/rad, refined three times to +-1 step around
    # its best point: last steps 5e-5 A and 2.5e-9 N m s/rad, so within half a step of the truth
    assert got_i0 == pytest.approx(i0, abs=2.6e-5) and got_b == pytest.approx(b, abs=1.3e-9)


def test_fit_keeps_the_viscous_drag_non_negative(fit_drag, monkeypatch):
    """A target that only a negative drag would meet exactly: b stays at 0, and i_0 is the best
    no-load current with b = 0 (found here by a fine scan)."""
    speeds = np.array(list(LOADS))
    target = hand_power(0.3, -1e-5)
    monkeypatch.setattr(fit_drag, "published_motion_power", lambda v: target[np.searchsorted(speeds, v)])
    got_i0, got_b = fit_drag.fit(samples())
    assert got_b == 0.0
    scan = np.linspace(0, 1, 20001)
    best = scan[np.argmin([np.sum((hand_power(i, 0.0) - target) ** 2) for i in scan])]
    assert got_i0 == pytest.approx(best, abs=1e-4)
