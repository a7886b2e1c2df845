"""Trapezoidal motion profiles, as GRBL's planner gives a single block that starts and ends at rest.

Velocity ramps up at the axis acceleration to the feed rate (capped at the axis maximum rate),
cruises, and ramps down; short moves never reach the feed rate (triangular profile).
Simplification: consecutive blocks are not blended (each starts and ends at rest), which for a
plate lowered in single small steps is what GRBL does anyway.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Profile:
    """Motion over ``distance_mm`` (>= 0) with peak speed ``v_mm_s`` and acceleration ``a_mm_s2``."""

    distance_mm: float
    v_mm_s: float
    a_mm_s2: float
    ramp_s: float
    cruise_s: float

    @property
    def duration_s(self) -> float:
        """Total time of the move in s."""
        return 2.0 * self.ramp_s + self.cruise_s

    def at(self, t_s: float) -> tuple[float, float]:
        """Return (distance covered in mm, speed in mm/s) ``t_s`` after the start."""
        a, v, ramp = self.a_mm_s2, self.v_mm_s, self.ramp_s
        if t_s <= 0.0:
            return 0.0, 0.0
        if t_s < ramp:
            return 0.5 * a * t_s * t_s, a * t_s
        ramp_mm = 0.5 * a * ramp * ramp
        if t_s < ramp + self.cruise_s:
            return ramp_mm + v * (t_s - ramp), v
        left = self.duration_s - t_s
        if left <= 0.0:
            return self.distance_mm, 0.0
        return self.distance_mm - 0.5 * a * left * left, a * left

    def stop_from(self, t_s: float) -> tuple[float, float]:
        """Decelerate at once from time ``t_s``: return (distance at rest in mm, time of rest in s)."""
        s, v = self.at(t_s)
        if t_s >= self.ramp_s + self.cruise_s:
            return self.distance_mm, self.duration_s  # already ramping down: the planned stop
        return min(s + v * v / (2.0 * self.a_mm_s2), self.distance_mm), t_s + v / self.a_mm_s2


def profile(distance_mm: float, feed_mm_min: float, accel_mm_s2: float) -> Profile:
    """Return the rest-to-rest profile of a move of |distance_mm| at ``feed_mm_min``."""
    d = abs(distance_mm)
    v = feed_mm_min / 60.0
    if d <= 0.0 or v <= 0.0:
        return Profile(d, 0.0, accel_mm_s2, 0.0, 0.0)
    if d >= v * v / accel_mm_s2:
        return Profile(d, v, accel_mm_s2, v / accel_mm_s2, (d - v * v / accel_mm_s2) / v)
    peak = math.sqrt(accel_mm_s2 * d)
    return Profile(d, peak, accel_mm_s2, peak / accel_mm_s2, 0.0)
