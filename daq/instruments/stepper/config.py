"""What the stepper driver needs of a GRBL controller's ``$$`` settings, checked at connect.

Every setting the driver depends on is either honoured or refused here, in one line naming
the setting, its value, what is allowed and why (gnea/grbl doc/markdown/settings.md):

* ``$13`` report inches: refused when 1.  Positions would be printed to 0.0001 in (2.54 um),
  coarser than the 1 um a lowering is measured to, and every position the run records would
  be a converted, rounded one.
* ``$10`` status report mask: honoured for any value.  Bit 0 chooses ``MPos`` or ``WPos``
  (the driver reads either, and jogs in the same frame); bit 1 adds ``Bf:``, which the driver
  does not need.  1.1h uses no other bits.
* ``$20`` soft limits and ``$132`` Z travel: honoured.  With soft limits on, a move whose
  target lies outside ``-$132 .. 0`` mm (machine frame) is refused before it is sent, naming
  both settings; a travel of 0 leaves no room to lower the plate and is refused at connect.
  ``$130``/``$131`` (X, Y) are not used.
* ``$102`` Z steps/mm: refused when below 200 (a step longer than 5 um cannot place the plate
  within the runaway bar of 5 um); it sets the driver's tolerances.  ``$100``/``$101``: not used.
* ``$112`` Z maximum rate: honoured.  GRBL runs a jog at ``min(F, $112)``, so the driver times
  and watches its moves at that speed; below 1 mm/min (GRBL's floor, which would then set the
  speed instead of the setting) it is refused.  ``$110``/``$111``: not used.
* ``$122`` Z acceleration: refused when 0 or less (GRBL's planner divides by it and hangs at the
  next move); it gives the stopping distance after a jog cancel.  ``$120``/``$121``: not used.

A setting missing from the listing keeps GRBL's default for this rig (a truncated listing from
an abbreviated script); a controller that reports inches without listing ``$13`` is caught by
the status parser, which reads 4 decimals as inches (``protocol.parse_status``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from daq.errors import DeviceError

DEVICE = "stepper"
MIN_STEPS_PER_MM = 200.0  # a step of at most 5 um: the runaway bar
MIN_RATE_MM_MIN = 1.0  # planner.c MINIMUM_FEED_RATE
DEFAULTS = {10: 1.0, 13: 0.0, 20: 0.0, 102: 1000.0, 112: 500.0, 122: 10.0, 132: 200.0}


@dataclass(frozen=True)
class StageConfig:
    """The controller settings the driver honours, as numbers with units.

    ``speed_mm_min`` is the speed a jog at the driver's feed really runs at: ``min(F, $112)``.
    """

    steps_per_mm: float  # $102
    max_rate_mm_min: float  # $112
    accel_mm_s2: float  # $122
    soft_limits: bool  # $20
    max_travel_mm: float  # $132
    reports_mpos: bool  # $10 bit 0
    speed_mm_min: float

    @property
    def step_um(self) -> float:
        """One motor step in micrometres."""
        return 1000.0 / self.steps_per_mm


def read_config(settings: dict[int, str], *, feed_mm_min: float) -> StageConfig:
    """Check the ``$$`` listing ``settings`` (number -> text) and return what the driver uses.

    Raises ``DeviceError`` (command ``$$``, the setting as reply) for a setting the driver
    cannot honour, in one line saying what to change.
    """
    value = {n: _number(settings, n) for n in DEFAULTS}
    if int(value[13]) != 0:
        _refuse(13, settings, "reports positions in inches (0.0001 in = 2.54 um), coarser than the 1 um a "
                "lowering is measured to; set $13=0 (report mm)")
    if not value[102] >= MIN_STEPS_PER_MM:
        _refuse(102, settings, f"Z steps/mm must be at least {MIN_STEPS_PER_MM:g} (a step of at most 5 um) for "
                "the plate to be placed within 5 um")
    if not value[112] >= MIN_RATE_MM_MIN:
        _refuse(112, settings, f"Z maximum rate must be at least {MIN_RATE_MM_MIN:g} mm/min")
    if not value[122] > 0.0:
        _refuse(122, settings, "Z acceleration must be above 0 mm/s^2 (GRBL hangs at the next move with 0)")
    soft = int(value[20]) != 0
    if soft and not value[132] > 0.0:
        _refuse(132, settings, "Z travel must be above 0 mm with soft limits on ($20=1): no room to lower the plate")
    return StageConfig(steps_per_mm=value[102], max_rate_mm_min=value[112], accel_mm_s2=value[122],
                       soft_limits=soft, max_travel_mm=value[132], reports_mpos=bool(int(value[10]) & 1),
                       speed_mm_min=min(feed_mm_min, value[112]))


def _number(settings: dict[int, str], number: int) -> float:
    if number not in settings:
        return DEFAULTS[number]
    try:
        value = float(settings[number])
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise DeviceError(DEVICE, "$$", f"${number}", f"setting ${number}={settings[number]!r} is not a number",
                          f"${number}={settings[number]}")
    return value


def _refuse(number: int, settings: dict[int, str], why: str) -> None:
    text = f"${number}={settings.get(number, '')}"
    raise DeviceError(DEVICE, "$$", f"${number}", f"refused: {why}", text)
