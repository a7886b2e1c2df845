"""The simulated GRBL's float32 rounding (``simulator.devices.grbl.floats.f32``) against numpy's float32 cast.

``f32`` rounds through ``struct`` (C's ``(float)`` cast) for speed; numpy's ``float32`` is the
independent reference here.  Compared bit for bit (the sign of zero included) on random values over
every range that matters: ordinary, huge (overflow to an infinity), subnormal, exact ties between
two float32 neighbours (round half to even), and the edges of the float32 range.
"""

from __future__ import annotations

import math
import struct

import numpy as np

from simulator.devices.grbl.floats import f32


def _numpy_f32(x: float) -> float:
    with np.errstate(over="ignore", invalid="ignore"):
        return float(np.float32(x))


def _bits(x: float) -> bytes:
    return struct.pack("<d", x)


def test_f32_gives_numpys_float32_bit_for_bit():
    rng = np.random.default_rng(23)
    values = [float(v) for scale in (1.0, 1e3, 1e30, 1e39, 1e-40, 1e-45) for v in rng.normal(0.0, scale, 3000)]
    for v in rng.normal(0.0, 100.0, 3000):  # exact midpoints between float32 neighbours: ties go to even
        a = np.float32(v)
        values.append((float(a) + float(np.nextafter(a, np.float32(np.inf)))) / 2.0)
    top = float(np.finfo(np.float32).max)
    values += [0.0, -0.0, math.inf, -math.inf, top, -top, top * (1 + 2**-25), top * (1 + 2**-24), -top * (1 + 2**-24),
               2.0**-149, 2.0**-150, 3 * 2.0**-151, -(2.0**-150), 1e300, -1e300]
    wrong = [v for v in values if _bits(f32(v)) != _bits(_numpy_f32(v))]
    assert not wrong, wrong[:5]
    assert math.isnan(f32(math.nan))


def test_the_cached_status_report_coordinates_print_as_the_firmware_routines_do():
    # coordinate_text, rate_text and position_text are cached (a campaign prints the same positions
    # millions of times); the uncached print_float chain is the reference, for every sign of zero
    from simulator.devices.grbl.floats import print_float, steps_to_mm
    from simulator.devices.grbl.units import INCH_PER_MM, coordinate_text, position_text, rate_text

    rng = np.random.default_rng(5)
    spm = (250.0, 250.0, 3200.0)
    for steps in [(0, 0, 0), (0, 0, -1), (7, -3, 12345)] + [tuple(int(s) for s in rng.integers(-40000, 40000, 3))
                                                             for _ in range(300)]:
        for inches in (False, True):
            expected = []
            for s, k in zip(steps, spm, strict=True):
                mm = steps_to_mm(s, k)
                expected.append(print_float(f32(mm * INCH_PER_MM), 4) if inches else print_float(mm, 3))
            assert position_text(steps, spm, inches) == ",".join(expected)  # twice: the second from the cache
            assert position_text(steps, spm, inches) == ",".join(expected)
    assert coordinate_text(-0.0, False) == coordinate_text(0.0, False) == "0.000" == print_float(-0.0, 3)
    assert coordinate_text(-1e-9, False) == print_float(-1e-9, 3) == "-0.000"
    for feed in (0.0, 6.0, 1.7, 99.5, 100.0):
        assert rate_text(feed, False) == print_float(feed, 0)
        assert rate_text(feed, True) == print_float(f32(feed * INCH_PER_MM), 1)
