"""GRBL's number handling, bit for bit: single-precision floats as the firmware computes them.

GRBL keeps every position, setting and parsed value as a 32-bit IEEE float, and the build
that runs on a PC (grbl-sim, the reference the simulator is checked against) evaluates
``float *= 0.01`` in double and rounds back to float, as C does with a ``double`` literal.
Doing the same here matters: fifteen ``Z-0.030`` jogs followed by ``Z0.200 Z0.200 Z0.050``
leave the parser a few 1e-8 mm *above* 0, so the last jog is refused with ``error:15``.

Every value here is a Python float that holds an exactly representable float32; :func:`f32`
rounds a double result to float32. A double holds more than twice float32's precision, so a
single ``+ - * /`` done in double and rounded once gives the IEEE single-precision result.
"""

from __future__ import annotations

import math
import struct

MAX_INT_DIGITS = 8  # read_float keeps at most this many significant digits
_FLOAT32 = struct.Struct("<f")  # packing is C's (float) cast: round to nearest even, subnormals included


def f32(x: float) -> float:
    """Round ``x`` to the nearest float32 (overflow gives +-inf, as the FPU does).

    ``struct`` rather than ``numpy.float32``: the status reports of a simulated campaign call this
    over a million times, and numpy's scalar with its ``errstate`` costs ten times as much per call.
    """
    try:
        return float(_FLOAT32.unpack(_FLOAT32.pack(x))[0])
    except OverflowError:  # rounded past FLT_MAX: the FPU gives an infinity of the same sign
        return math.copysign(math.inf, x)


def read_float(line: str, i: int) -> tuple[float | None, int]:
    """GRBL's ``read_float`` (nuts_bolts.c) from position ``i``: (value or None, next index).

    Optional sign, digits with at most one point, no exponent; digits past the eighth are
    dropped (counted in the exponent only before the point). None when no digit was read.
    """
    n = len(line)
    negative = False
    if i < n and line[i] in "+-":
        negative = line[i] == "-"
        i += 1
    intval = exp = ndigit = 0
    decimal = False
    while i < n:
        c = line[i]
        if "0" <= c <= "9":
            ndigit += 1
            if ndigit <= MAX_INT_DIGITS:
                if decimal:
                    exp -= 1
                intval = intval * 10 + (ord(c) - 48)
            elif not decimal:
                exp += 1
        elif c == "." and not decimal:
            decimal = True
        else:
            break
        i += 1
    if not ndigit:
        return None, i
    value = f32(intval)
    if value != 0.0:
        while exp <= -2:
            value = f32(value * 0.01)
            exp += 2
        if exp < 0:
            value = f32(value * 0.1)
        while exp > 0:
            value = f32(value * 10.0)
            exp -= 1
    return (-value if negative else value), i


def print_float(value: float, decimals: int) -> str:
    """GRBL's ``printFloat`` (print.c): scale, add 0.5, truncate to an unsigned 32-bit integer.

    A small negative value prints as ``-0.000``; NaN and infinities print as ``0.000`` (the
    x86-64 conversion of a non-finite float to ``long`` gives 0 in its low 32 bits).
    """
    sign = ""
    if value < 0.0:
        sign, value = "-", -value
    d = decimals
    while d >= 2:
        value = f32(value * 100.0)
        d -= 2
    if d:
        value = f32(value * 10.0)
    value = f32(value + 0.5)
    whole = int(value) if math.isfinite(value) and value < 2.0**63 else 0
    whole &= 0xFFFFFFFF
    digits = str(whole) if whole else ""
    digits = digits.rjust(decimals, "0")
    if len(digits) == decimals:
        digits = "0" + digits
    return sign + (digits[:-decimals] + "." + digits[-decimals:] if decimals else digits)


def lround_i32(value: float) -> int:
    """C ``lround`` into GRBL's ``int32_t`` step counts (non-finite or huge values give 0)."""
    if not math.isfinite(value) or abs(value) >= 2.0**63:
        return 0
    r = math.floor(abs(value) + 0.5)
    r = -r if value < 0.0 else r
    r &= 0xFFFFFFFF
    return r - (1 << 32) if r >= 1 << 31 else r


def steps_to_mm(steps: int, steps_per_mm: float) -> float:
    """Machine position of a step count, as ``system_convert_axis_steps_to_mpos`` (float divide)."""
    if steps_per_mm == 0.0:
        return math.nan if steps == 0 else math.copysign(math.inf, steps)
    return f32(f32(steps) / steps_per_mm)


def trunc_u8(value: float) -> int:
    """``(uint8_t) trunc(value)`` as the x86-64 build does it (through a 32-bit int)."""
    if not math.isfinite(value) or abs(value) >= 2.0**31:
        return 0
    return int(value) & 0xFF
