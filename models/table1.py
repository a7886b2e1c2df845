"""The seed paper's Table 1 (Vanel et al., PRL 84, 1439 (2000)) and its rig constants.

These are *published fit results*, kept as data so that tests, the simulator and the
documentation quote one source.  Rig: tube diameter 3.8 cm, glass beads of grain density
2.6 g/cm3 and diameter 2 mm, wall friction angle 22 deg (+-2), internal friction 25 deg (+-2).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

DIAMETER_CM = 3.8
GRAIN_DENSITY_G_CM3 = 2.6
GRAIN_DIAMETER_CM = 0.2
PHI_W_DEG = 22.0
PHI_DEG = 25.0
PLATE_STIFFNESS_N_M = 2.0e4


@dataclass(frozen=True)
class Table1Row:
    """One density of Table 1: fitted errors E and parameters of each model."""

    density_g_cm3: float
    e_ife: float
    e_janssen: float
    janssen_m_inf_g: float
    janssen_k: float
    e_osl: float
    eta1: float
    eta2: float


TABLE1: tuple[Table1Row, ...] = (
    Table1Row(1.51, 5.96, 2.11, 61.9, 0.65, 0.89, 0.55, 1.03),
    Table1Row(1.53, 8.55, 2.28, 55.3, 0.74, 0.94, 0.64, 0.97),
    Table1Row(1.56, 10.1, 2.28, 52.3, 0.80, 1.02, 0.71, 0.85),
    Table1Row(1.59, 12.4, 2.30, 48.5, 0.87, 1.08, 0.87, 0.49),
)
"""Table 1's four rows by packing density (g/cm3): the fit errors E of IFE, Janssen and OSL, Janssen's
M_inf (g) and K, and OSL's eta1, eta2."""


class _Pchip:
    """Fritsch-Carlson monotone cubic (PCHIP) through the points, in plain Python.

    The same derivatives, coefficients and evaluation order as ``scipy.interpolate.PchipInterpolator``
    (so the values agree with it to the last bit; a test checks), without importing scipy.interpolate
    (0.5 s of CPU) into every process that only needs Table 1's parameters, such as a simulated rig.
    Defined on [xs[0], xs[-1]]; callers clamp.
    """

    def __init__(self, xs: list[float], ys: list[float]) -> None:
        h = [b - a for a, b in zip(xs, xs[1:], strict=False)]
        m = [(b - a) / dx for a, b, dx in zip(ys, ys[1:], h, strict=False)]
        d = [0.0] * len(xs)
        for k in range(1, len(xs) - 1):
            w1, w2 = 2.0 * h[k] + h[k - 1], h[k] + 2.0 * h[k - 1]
            same_sign = math.copysign(1.0, m[k]) == math.copysign(1.0, m[k - 1]) and m[k] != 0.0 and m[k - 1] != 0.0
            d[k] = 1.0 / ((w1 / m[k - 1] + w2 / m[k]) / (w1 + w2)) if same_sign else 0.0
        d[0] = self._edge(h[0], h[1], m[0], m[1])
        d[-1] = self._edge(h[-1], h[-2], m[-1], m[-2])
        self._xs = xs
        self._coefficients = []  # per interval, highest power first, in powers of (x - xs[k])
        for k, dx in enumerate(h):
            t = (d[k] + d[k + 1] - 2.0 * m[k]) / dx
            self._coefficients.append((t / dx, (m[k] - d[k]) / dx - t, d[k], ys[k]))

    @staticmethod
    def _edge(h0: float, h1: float, m0: float, m1: float) -> float:
        """The end derivative: a one-sided three-point estimate, kept shape-preserving."""
        d = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if _sign(d) != _sign(m0):
            return 0.0
        if _sign(m0) != _sign(m1) and abs(d) > 3.0 * abs(m0):
            return 3.0 * m0
        return d

    def __call__(self, x: float) -> float:
        k = min(max(bisect.bisect_right(self._xs, x) - 1, 0), len(self._coefficients) - 1)
        s, z, value = x - self._xs[k], 1.0, 0.0
        for c in reversed(self._coefficients[k]):  # as scipy's PPoly: the sum of c_j s^j, lowest power first
            value += c * z
            z *= s
        return value


def _sign(v: float) -> float:
    return 0.0 if v == 0.0 else math.copysign(1.0, v)


def _smooth(values: list[float]) -> _Pchip:
    return _Pchip([r.density_g_cm3 for r in TABLE1], values)


# Monotone cubic (PCHIP) through the four rows: it passes through every published value, like a
# linear interpolation, but without kinks at the rows.  A kink in eta(rho) puts a kink in the true
# M_e(rho), which the ensemble's linear interpolation between two density steps then misses
# (measured: +0.33 g, 16 standard errors, at 61 g and 1.53 g/cm3 on a noise-free simulated rig).
_ETA1, _ETA2 = _smooth([r.eta1 for r in TABLE1]), _smooth([r.eta2 for r in TABLE1])
_K = _smooth([r.janssen_k for r in TABLE1])
_RHO_RANGE = (TABLE1[0].density_g_cm3, TABLE1[-1].density_g_cm3)


def osl_parameters_at(density_g_cm3: float) -> tuple[float, float]:
    """Return (eta1, eta2) at a density: a monotone cubic through Table 1's rows.

    Outside [1.51, 1.59] g/cm3 the end rows are held constant (the paper gives no data
    there); callers that care must check the range themselves.
    """
    rho = min(max(float(density_g_cm3), _RHO_RANGE[0]), _RHO_RANGE[1])
    return float(_ETA1(rho)), float(_ETA2(rho))


def janssen_k_at(density_g_cm3: float) -> float:
    """Return Janssen's K at a density: a monotone cubic through Table 1 (ends held)."""
    rho = min(max(float(density_g_cm3), _RHO_RANGE[0]), _RHO_RANGE[1])
    return float(_K(rho))
