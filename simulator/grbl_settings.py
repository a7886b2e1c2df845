"""GRBL 1.1 ``$`` settings of the simulated controller: defaults from the scene, ``$$``, ``$n=v``.

Numbering and print formats as GRBL 1.1h's report.c: integer settings print bare, RPM
settings ($30, $31) with no decimals, the rest with three (``$102=3200.000``). Only Z drives
the plate; X and Y keep GRBL's defaults and exist so that the listing is complete.
"""

from __future__ import annotations

from .scenes import StepperSpec

INT_SETTINGS = {0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 32}
RPM_SETTINGS = {30, 31}
ORDER = (0, 1, 2, 3, 4, 5, 6, 10, 11, 12, 13, 20, 21, 22, 23, 24, 25, 26, 27, 30, 31, 32,
         100, 101, 102, 110, 111, 112, 120, 121, 122, 130, 131, 132)

INVALID_STATEMENT = 3
NEGATIVE_VALUE = 4
STEP_PULSE_MIN = 6
SOFT_LIMIT_ERROR = 10


def default_settings(spec: StepperSpec, *, hard_limits: bool) -> dict[int, float]:
    """Return the controller's settings for a scene (GRBL defaults except the Z axis)."""
    return {
        0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: 0,
        20: int(spec.soft_limits), 21: int(hard_limits), 22: int(spec.homing), 23: 0,
        24: spec.homing_feed_mm_min, 25: spec.homing_seek_mm_min, 26: 250, 27: spec.homing_pulloff_mm,
        30: 1000, 31: 0, 32: 0,
        100: 250.0, 101: 250.0, 102: spec.steps_per_mm,
        110: 500.0, 111: 500.0, 112: spec.max_rate_mm_min,
        120: 10.0, 121: 10.0, 122: spec.acceleration_mm_s2,
        130: 200.0, 131: 200.0, 132: spec.max_travel_mm,
    }


def format_setting(number: int, value: float) -> str:
    """Return one ``$$`` line, e.g. ``$102=3200.000``."""
    if number in INT_SETTINGS:
        return f"${number}={int(value)}"
    if number in RPM_SETTINGS:
        return f"${number}={value:.0f}"
    return f"${number}={value:.3f}"


def store_setting(settings: dict[int, float], number: float, value: float) -> int:
    """Apply ``$number=value``; return GRBL's status (0 ok) and leave settings unchanged on error."""
    n = int(number)
    if n != number or n not in settings:
        return INVALID_STATEMENT
    if value < 0.0:
        return NEGATIVE_VALUE
    if n == 0 and value < 3:
        return STEP_PULSE_MIN
    if n == 20 and int(value) and not int(settings[22]):
        return SOFT_LIMIT_ERROR
    if n in (100, 101, 102, 110, 111, 112, 120, 121, 122) and value <= 0.0:
        return INVALID_STATEMENT
    settings[n] = int(value) if n in INT_SETTINGS else float(value)
    if n == 22 and not int(value):
        settings[20] = 0  # GRBL clears soft limits when homing is switched off
    return 0
