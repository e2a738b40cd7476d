"""Fit the gearmotors' no-load drag to the Pioneer 3-DX's measured motion power.

Mei, Lu, Hu and Lee measured a Pioneer 3-DX's motion power at constant speeds and fitted
``P = 0.29 + 7.4 v`` W (IEEE Transactions on Robotics 22(3), 2006, "Deployment of mobile robots
with energy and timing constraints"; `qlmujoco.energy.PUBLISHED_MOTION_POWER`). The model without
the gearmotors' own drag draws a quarter of that. This script drives the robot straight on an open
floor at 0.1, 0.2, ..., 1.0 m/s (`qlmujoco.simulate.straight_line_power`, drag off: the drag is in
the energy model only, so one run per speed serves every candidate), then finds the no-load current
i_0 (Coulomb drag ``k_t i_0`` at the motor) and the viscous drag b (N m s/rad at the motor, >= 0)
that minimise the squared difference in watts to the published line, and prints both curves:

    python models/pioneer3dx/fit_drag.py

The defaults of `qlmujoco.energy.DriveTrain` are its result, rounded.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

import qlmujoco.simulate as sim
from qlmujoco.energy import PIONEER_DRIVE_TRAIN, PUBLISHED_MOTION_POWER, published_motion_power, run_energy

SPEEDS = tuple(round(0.1 * k, 1) for k in range(1, 11))
"""The speeds of the fit, m/s (the published range: 0.1 to 1 m/s)."""


def straight_line_samples(speeds=SPEEDS) -> dict[float, tuple[np.ndarray, np.ndarray, float]]:
    """Per speed: the measured window's applied wheel torques and speeds, and the physics step."""
    samples = {}
    original = sim._WheelLog.arrays
    for v in speeds:
        kept = {}

        def arrays(self, kept=kept):
            kept["arrays"] = original(self)
            return kept["arrays"]

        sim._WheelLog.arrays = arrays
        try:
            result = sim.straight_line_power(v, drive_train=replace(PIONEER_DRIVE_TRAIN, no_load_current=0.0,
                                                                    viscous_drag=0.0))
        finally:
            sim._WheelLog.arrays = original
        torque, speed = kept["arrays"]
        n = round(2.0 / 0.01)  # straight_line_power's default 2 s window at the 10 ms step
        samples[v] = (torque[-n:], speed[-n:], 0.01)
        assert abs(result.body_speed - v) < 0.01 * v, result
    return samples


def motion_power(samples, no_load_current: float, viscous_drag: float) -> np.ndarray:
    """The motor drivers' battery power at each speed, W, with this drag."""
    d = replace(PIONEER_DRIVE_TRAIN, no_load_current=no_load_current, viscous_drag=viscous_drag)
    return np.array([run_energy(t, w, dt, len(t) * dt, d).motor / (len(t) * dt) for t, w, dt in samples.values()])


def fit(samples) -> tuple[float, float]:
    """(i_0 A, b N m s/rad): least squares in watts against the published line, b >= 0; a 21 x 21
    grid, refined four times around its best point."""
    target = published_motion_power(np.array(list(samples)))
    best = (np.inf, 0.0, 0.0)
    i_range, b_range = (0.0, 1.0), (0.0, 5e-5)
    for _ in range(4):
        for i in np.linspace(*i_range, 21):
            for b in np.linspace(*b_range, 21):
                err = float(np.sum((motion_power(samples, i, b) - target) ** 2))
                if err < best[0]:
                    best = (err, float(i), float(b))
        di, db = (i_range[1] - i_range[0]) / 20, (b_range[1] - b_range[0]) / 20
        i_range = (max(0.0, best[1] - di), best[1] + di)
        b_range = (max(0.0, best[2] - db), best[2] + db)
    return best[1], best[2]


def main() -> None:
    samples = straight_line_samples()
    i0, b = fit(samples)
    speeds = np.array(list(samples))
    published = published_motion_power(speeds)
    without = motion_power(samples, 0.0, 0.0)
    fitted = motion_power(samples, i0, b)
    a, c = PUBLISHED_MOTION_POWER
    print(f"fitted no-load current i_0 = {i0:.4f} A (Coulomb drag k_t i_0 = {1e3 * PIONEER_DRIVE_TRAIN.torque_constant * i0:.2f} "
          f"mN m at the motor), viscous drag b = {b:.3g} N m s/rad")
    print(f"| speed (m/s) | published {a:g} + {c:g} v (W) | model without drag (W) | model with it (W) | difference |")
    print("| --- | --- | --- | --- | --- |")
    for v, p, w, f in zip(speeds, published, without, fitted):
        print(f"| {v:.1f} | {p:.3f} | {w:.3f} | {f:.3f} | {100 * (f / p - 1):+.1f} % |")
    slope, intercept = np.polyfit(speeds, fitted, 1)
    print(f"the model with the drag is the line {intercept:.3f} + {slope:.3f} v W (largest deviation from it "
          f"{np.max(np.abs(fitted - (intercept + slope * speeds))):.4f} W)")


if __name__ == "__main__":
    main()
