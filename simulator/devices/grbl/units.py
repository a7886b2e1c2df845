"""How GRBL 1.1h prints lengths and rates: mm, or inches when ``$13=1`` (print.c).

``printFloat_CoordValue`` prints a position with 3 decimals in mm, or ``n * INCH_PER_MM``
with 4 decimals in inches; ``printFloat_RateValue`` a feed with no decimals in mm/min, or
one decimal in in/min.  ``INCH_PER_MM`` is the double literal 0.0393701 (not 1/25.4): on
the PC build the product is formed in double and rounded to float when printed.  Settings
(``$$``) are always printed in mm.
"""

from __future__ import annotations

from .floats import f32, print_float

INCH_PER_MM = 0.0393701  # nuts_bolts.h
COORD_DECIMALS_MM, COORD_DECIMALS_INCH = 3, 4  # config.h N_DECIMAL_COORDVALUE_*
RATE_DECIMALS_MM, RATE_DECIMALS_INCH = 0, 1  # config.h N_DECIMAL_RATEVALUE_*


def coordinate_text(value_mm: float, inches: bool) -> str:
    """A position as GRBL prints it (``-0.030`` in mm, ``-0.0012`` in inches)."""
    if inches:
        return print_float(f32(value_mm * INCH_PER_MM), COORD_DECIMALS_INCH)
    return print_float(value_mm, COORD_DECIMALS_MM)


def rate_text(value_mm_min: float, inches: bool) -> str:
    """A feed rate as GRBL prints it (``6`` in mm/min, ``0.2`` in in/min)."""
    if inches:
        return print_float(f32(value_mm_min * INCH_PER_MM), RATE_DECIMALS_INCH)
    return print_float(value_mm_min, RATE_DECIMALS_MM)
