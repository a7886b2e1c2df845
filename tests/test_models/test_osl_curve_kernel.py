"""The curve's post-processing in one kernel call (``lattice.curve``, ``lattice_numpy.curve``) against
independent references: the defining formula of the error estimate and, for the mass-balance residual,
the exact 2D slab and numpy's own trapezoid rule.

Two things were recomputed when the post-processing moved into the kernels: 2^p of the observed order
p = log2(|d1|/|d2|) is taken as the clipped ratio itself (no logarithm), and the base integral of
sigma_zz is summed in order.  Both must agree with what they stand for, to rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.osl import lattice, lattice_numpy, solver
from models.osl.exact2d import osl2d_exact_f
from models.osl.params import m_inf_unit


def _defining_bound(d1: float, d2: float) -> float:
    """max(|d2|, |d1|/4) / (2^p - 1), p = log2(|d1|/|d2|) clipped to [0.3, 2] (0.3 unless d1 d2 > 0)."""
    p = 0.3
    if d1 * d2 > 0.0:
        p = min(max(math.log2(abs(d1) / abs(d2)), 0.3), 2.0)
    return max(abs(d2), 0.25 * abs(d1)) / (2.0**p - 1.0)


def test_the_error_bound_is_the_observed_order_formula() -> None:
    rng = np.random.default_rng(5)
    d2 = rng.normal(0.0, 1.0, 400) * 10.0 ** rng.uniform(-12, 0, 400)
    ratio = 10.0 ** rng.uniform(-2, 2, 400) * rng.choice([-1.0, 1.0], 400)  # orders below 0.3, above 2, sign changes
    d1 = d2 * ratio
    d1[:5], d2[5:10] = 0.0, 0.0  # a difference that vanishes
    d1[10:13] = d2[10:13] * 2.0**0.3  # exactly at the low clip
    d1[13:16] = d2[13:16] * 4.0  # exactly at the high clip
    ref = np.array([_defining_bound(a, b) for a, b in zip(d1, d2, strict=True)])
    compiled = np.array([lattice._bound(a, b) for a, b in zip(d1, d2, strict=True)])
    numpy_ = lattice_numpy._bound(d1, d2)
    assert np.array_equal(compiled, numpy_)  # the two kernels round alike
    np.testing.assert_allclose(compiled, ref, rtol=1e-14, atol=0.0)
    assert (ref > 0).sum() > 390  # the comparison compared something


@pytest.mark.parametrize(("eta1", "mu_w"), [(0.6, 0.5), (1.2, 0.3)])
@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_the_balance_residual_is_the_base_integral_against_the_exact_slab(eta1, mu_w, kernels, monkeypatch) -> None:
    # 2D, eta2 = 0: the lattice's wall trace is exact to rounding (exact2d), so the residual is the base
    # integral of sigma_zz (trapezoid on the fine march's 2N + 1 nodes) against the exact M_e, at the
    # curve's probe depths (N_PROBES, evenly spaced down to the deepest point)
    monkeypatch.setattr(solver, "KERNELS", kernels)
    n, x_max = 32, 3.0
    c = solver.osl_curve(np.linspace(0.0, x_max, 9), eta1=eta1, eta2=0.0, mu_w=mu_w, dimension=2, resolution=n)
    m_inf = m_inf_unit(eta1, 0.0, mu_w, 2)
    probe_x = np.linspace(0.0, x_max, solver._N_PROBES + 1)[1:]
    field = solver.osl_field(probe_x * m_inf, eta1=eta1, eta2=0.0, mu_w=mu_w, dimension=2, resolution=2 * n)
    base = np.trapezoid(field.sigma_zz, field.r, axis=1) / m_inf  # int_0^R sigma_zz dx, as f0
    exact = osl2d_exact_f(probe_x, eta1=eta1, mu_w=mu_w)[0]
    expected = float(np.max(np.abs(base - exact)))
    assert c.balance_residual is not None and expected > 1e-8  # a residual there is to be found
    assert abs(c.balance_residual - expected) <= 1e-12
