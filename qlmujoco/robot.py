"""Kinematic parameters of the Pioneer 3-DX shared by the MJCF model and the controllers.

The MJCF model in ``models/pioneer3dx/`` uses the same numbers; its README gives their sources.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class DiffDrive:
    """A differential-drive base.

    Attributes:
        wheel_radius: driven wheel radius, m.
        track: distance between the two driven wheels' contact points, m.
        max_wheel_speed: wheel speed limit, rad/s.
    """

    wheel_radius: float = 0.0975
    track: float = 0.33
    max_wheel_speed: float = 12.3

    def wheel_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) wheel speeds in rad/s for body speed ``v`` (m/s) and yaw rate ``omega``
        (rad/s), before saturation."""
        half = 0.5 * self.track
        return ((v - omega * half) / self.wheel_radius, (v + omega * half) / self.wheel_radius)

    def body_speeds(self, left: float, right: float) -> tuple[float, float]:
        """(v in m/s, omega in rad/s) of wheel speeds ``left``, ``right`` in rad/s."""
        r = self.wheel_radius
        return (0.5 * r * (left + right), r * (right - left) / self.track)


PIONEER_3DX = DiffDrive()
