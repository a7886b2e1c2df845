"""The numpy march (``models.osl.lattice_numpy``) gives the bits of numba's compiled one (``lattice``).

The numpy march exists so that a single ``daq predict --model osl`` need not load numba; the
compiled march is the reference here (it is itself checked against closed forms and an independent
march in test_osl.py and test_osl_review.py).  Equality is exact: same scheme, same operations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.osl import lattice, lattice_numpy, solver
from models.osl.params import characteristics

# (eta1, eta2, mu_w, 3D, n, depth): the paper's fit, eta2 < 0, a slab, a very coarse lattice
CASES = [(0.55, 1.03, math.tan(math.radians(22.0)), True, 64, 3.0), (0.8, -0.5, 0.3, True, 32, 5.0),
         (0.6, 0.5, 0.5, False, 50, 4.0), (1.5, 0.2, 0.9, True, 17, 2.0)]


@pytest.mark.parametrize("case", CASES)
def test_the_numpy_march_gives_the_compiled_bits(case):
    eta1, eta2, mu_w, three_d, n, depth = case
    ch = characteristics(eta1, eta2)
    probes = np.linspace(0.0, depth, 7)
    args = (eta1, ch.c_plus, ch.c_minus_abs, mu_w, three_d, n, depth, probes, np.array([0.5, 2.0]),
            np.array([0.8 * depth, 0.5 * depth]))
    compiled, numpy_ = lattice.march(*args), lattice_numpy.march(*args)
    for name, a, b in zip(("h", "wall_s", "probe_p", "probe_s", "tension_min", "tension_r", "tension_z"),
                          compiled, numpy_, strict=True):
        assert np.array_equal(a, b), name
    assert np.isfinite(compiled[4]).all() and compiled[1].size > 10  # the tension check and the march did run

    h, wall_s = compiled[0], compiled[1]
    z = np.random.default_rng(1).uniform(0.0, (wall_s.size - 1) * h, 300)
    for a, b in zip(lattice.interpolate(z, h, np.cumsum(wall_s), 1.0 - 2.0 * wall_s, n),
                    lattice_numpy.interpolate(z, h, np.cumsum(wall_s), 1.0 - 2.0 * wall_s, n), strict=True):
        assert np.array_equal(a, b)


def test_a_curve_is_the_same_whichever_march(monkeypatch):
    # the whole curve, with an overload (tension check) and the diagnostics, at predict's resolution
    kwargs = dict(eta1=0.55, eta2=1.03, mu_w=math.tan(math.radians(22.0)), resolution=128,
                  overloads_over_m_inf=[0.4])
    x = [0.1, 0.9, 1.9, 2.5]
    curves = {}
    for kernels in ("compiled", "numpy"):
        monkeypatch.setattr(solver, "KERNELS", kernels)
        curves[kernels] = solver.osl_curve(x, **kwargs)
    for name in solver.OslCurve._fields:
        a, b = getattr(curves["compiled"], name), getattr(curves["numpy"], name)
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b, name
    assert curves["numpy"].f0_converged[:2].all() and curves["numpy"].tension  # a curve with something in it
