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
