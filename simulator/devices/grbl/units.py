"""How GRBL 1.1h prints lengths and rates: mm, or inches when ``$13=1`` (print.c).

``printFloat_CoordValue`` prints a position with 3 decimals in mm, or ``n * INCH_PER_MM``
with 4 decimals in inches; ``printFloat_RateValue`` a feed with no decimals in mm/min, or
one decimal in in/min.  ``INCH_PER_MM`` is the double literal 0.0393701 (not 1/25.4): on
the PC build the product is formed in double and rounded to float when printed.  Settings
(``$$``) are always printed in mm.
"""

from __future__ import annotations

import functools

from .floats import f32, print_float, steps_to_mm

INCH_PER_MM = 0.0393701  # nuts_bolts.h
COORD_DECIMALS_MM, COORD_DECIMALS_INCH = 3, 4  # config.h N_DECIMAL_COORDVALUE_*
RATE_DECIMALS_MM, RATE_DECIMALS_INCH = 0, 1  # config.h N_DECIMAL_RATEVALUE_*


# The two below are pure and cached: a simulated campaign prints a few million coordinates, the same
# few thousand stage positions again and again, and print_float's float32 steps cost microseconds.
# (An equal key is an equal value: 0.0 and -0.0, the only equal floats that differ, both print 0.000.)
@functools.lru_cache(maxsize=16384)
def coordinate_text(value_mm: float, inches: bool) -> str:
    """A position as GRBL prints it (``-0.030`` in mm, ``-0.0012`` in inches)."""
    if inches:
        return print_float(f32(value_mm * INCH_PER_MM), COORD_DECIMALS_INCH)
    return print_float(value_mm, COORD_DECIMALS_MM)


@functools.lru_cache(maxsize=4096)
def rate_text(value_mm_min: float, inches: bool) -> str:
    """A feed rate as GRBL prints it (``6`` in mm/min, ``0.2`` in in/min)."""
    if inches:
        return print_float(f32(value_mm_min * INCH_PER_MM), RATE_DECIMALS_INCH)
    return print_float(value_mm_min, RATE_DECIMALS_MM)


@functools.lru_cache(maxsize=16384)
def position_text(steps: tuple[int, ...], steps_per_mm: tuple[float, ...], inches: bool) -> str:
    """A position as a status report prints it (``0.000,0.000,-0.030``), from whole steps (cached, pure)."""
    return ",".join(coordinate_text(steps_to_mm(s, spm), inches) for s, spm in zip(steps, steps_per_mm, strict=True))
