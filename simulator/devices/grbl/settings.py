"""GRBL 1.1 ``$`` settings of the simulated controller: defaults from the scene, ``$$``, ``$n=v``.

Numbering, checks and print formats as GRBL 1.1h's settings.c and report.c: values are
single-precision floats; bit masks and small integers are stored as ``uint8`` (``$10=300``
keeps 44), switches as 0/1 (``$20=5`` reads back ``$20=1``); RPM settings ($30, $31) print
with no decimals, the other real-valued ones with three (``$102=3200.000``). Zero is
accepted where the firmware accepts it (``$102=0`` -> ``ok``), and no step-rate limit is
checked (the default build leaves MAX_STEP_RATE_HZ off). Only Z drives the plate; X and Y keep GRBL's
defaults and exist so that the listing is complete.
"""

from __future__ import annotations

from ...scenes import StepperSpec
from .floats import f32, print_float, trunc_u8

SWITCH_SETTINGS = {4, 5, 6, 13, 20, 21, 22, 32}
BYTE_SETTINGS = {0, 1, 2, 3, 10, 23, 26}
INT_SETTINGS = SWITCH_SETTINGS | BYTE_SETTINGS
RPM_SETTINGS = {30, 31}  # printed with no decimals (N_DECIMAL_RPMVALUE)
ORDER = (0, 1, 2, 3, 4, 5, 6, 10, 11, 12, 13, 20, 21, 22, 23, 24, 25, 26, 27, 30, 31, 32,
         100, 101, 102, 110, 111, 112, 120, 121, 122, 130, 131, 132)

INVALID_STATEMENT = 3
NEGATIVE_VALUE = 4
STEP_PULSE_MIN = 6
SOFT_LIMIT_ERROR = 10


def default_settings(spec: StepperSpec, *, hard_limits: bool) -> dict[int, float]:
    """Return the controller's settings for a scene (GRBL defaults except the Z axis)."""
    values = {
        0: 10, 1: 25, 2: 0, 3: 0, 4: 0, 5: 0, 6: 0, 10: 1, 11: 0.010, 12: 0.002, 13: int(spec.report_inches),
        20: int(spec.soft_limits), 21: int(hard_limits), 22: int(spec.homing), 23: 0,
        24: spec.homing_feed_mm_min, 25: spec.homing_seek_mm_min, 26: 250, 27: spec.homing_pulloff_mm,
        30: 1000, 31: 0, 32: 0,
        100: 250.0, 101: 250.0, 102: spec.steps_per_mm,
        110: 500.0, 111: 500.0, 112: spec.max_rate_mm_min,
        120: 10.0, 121: 10.0, 122: spec.acceleration_mm_s2,
        130: 200.0, 131: 200.0, 132: spec.max_travel_mm,
    }
    return {n: (int(v) if n in INT_SETTINGS else f32(v)) for n, v in values.items()}


def format_setting(number: int, value: float) -> str:
    """Return one ``$$`` line, e.g. ``$102=3200.000``."""
    if number in INT_SETTINGS:
        return f"${number}={int(value)}"
    return f"${number}={print_float(value, 0 if number in RPM_SETTINGS else 3)}"


def store_setting(settings: dict[int, float], number: int, value: float) -> int:
    """Apply ``$number=value`` (number already truncated to 0..255); return GRBL's status."""
    if value < 0.0:
        return NEGATIVE_VALUE
    n = number
    if n >= 100:
        axis, kind = (n - 100) % 10, (n - 100) // 10
        if axis > 2 or kind > 3:
            return INVALID_STATEMENT
        settings[n] = f32(value)
        return 0
    if n not in settings:
        return INVALID_STATEMENT
    int_value = trunc_u8(value)
    if n == 0 and int_value < 3:
        return STEP_PULSE_MIN
    if n == 20 and int_value and not settings[22]:
        return SOFT_LIMIT_ERROR
    if n in SWITCH_SETTINGS:
        settings[n] = 1 if int_value else 0
    elif n in BYTE_SETTINGS:
        settings[n] = int_value
    else:
        settings[n] = f32(value)
    if n == 22 and not int_value:
        settings[20] = 0  # GRBL clears soft limits when homing is switched off
    return 0
