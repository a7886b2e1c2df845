"""``osl_curve(..., estimates=False)``, the values an optimiser's residuals need, and nothing it could mistake.

The values must be those of a full call bit for bit (so a fit takes the same path either way), and
nothing may pass as vouched for: every error NaN, every flag False, no converged range.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.osl import solver
from models.osl.solver import osl_curve, osl_values

MU_W = math.tan(math.radians(22.0))


@pytest.mark.parametrize(("eta1", "eta2"), [(0.55, 1.03), (0.87, 0.49), (0.7, -0.4)])
def test_values_only_gives_the_full_calls_values_and_vouches_for_none(eta1, eta2):
    x = np.array([0.05, 0.4, 1.0, 1.9, 2.6, 3.5, 9.0])  # 9.0 lies past M_e's undefined depth for row 1
    full = osl_curve(x, eta1=eta1, eta2=eta2, mu_w=MU_W, diagnostics=False)
    bare = osl_curve(x, eta1=eta1, eta2=eta2, mu_w=MU_W, diagnostics=False, estimates=False)
    assert np.array_equal(bare.f0, full.f0) and np.array_equal(bare.fq, full.fq)
    assert full.f0_converged.any()  # the full call does vouch for some: the comparison means something
    assert not bare.f0_converged.any() and not bare.fq_converged.any()
    assert np.isnan(bare.f0_error).all() and np.isnan(bare.fq_error).all()
    assert bare.f0_converged_to_x == 0.0 and bare.fq_converged_to_x == 0.0
    assert any("values only" in w for w in bare.warnings)


@pytest.mark.parametrize(("eta1", "eta2"), [(0.55, 1.03), (0.87, 0.49), (0.7, -0.4)])
@pytest.mark.parametrize("resolution", [16, 64])
@pytest.mark.parametrize("dimension", [3, 2])
@pytest.mark.parametrize("kernels", ["compiled", "numpy"])
def test_osl_values_are_the_full_calls_values_bit_for_bit(eta1, eta2, resolution, dimension, kernels, monkeypatch):
    # the fits' residuals take osl_values (no curve built; compiled: lattice.values, one call for both
    # marches, the extrapolation and the interpolation): the same bits as a full call, at every resolution
    # a fit uses, past the undefined depth too (the deep asymptote), with either march
    monkeypatch.setattr(solver, "KERNELS", kernels)
    x = np.array([0.05, 0.4, 1.0, 1.9, 2.6, 3.5, 9.0])
    full = osl_curve(x, eta1=eta1, eta2=eta2, mu_w=MU_W, diagnostics=False, resolution=resolution,
                     dimension=dimension)
    f0, fq = osl_values(x, eta1=eta1, eta2=eta2, mu_w=MU_W, resolution=resolution, dimension=dimension)
    assert np.array_equal(f0, full.f0) and np.array_equal(fq, full.fq)


def test_registry_values_only_evaluation_vouches_for_nothing():
    # Options(estimates=False), what Problem.residuals asks for, with and without an overload
    from models.registry import Column, Options, get_model

    spec, column = get_model("osl"), Column(1.51, 3.8, 22.0, 3)
    m_t, q = np.linspace(5.0, 190.0, 12), np.array([0.0] * 6 + [20.0] * 6)
    full = spec.evaluate({"eta1": 0.55, "eta2": 1.03}, column, m_t, q, Options(diagnostics=False))
    bare = spec.evaluate({"eta1": 0.55, "eta2": 1.03}, column, m_t, q, Options(diagnostics=False, estimates=False))
    assert np.array_equal(bare.mass_apparent_g, full.mass_apparent_g)
    assert np.asarray(full.converged).any() and not np.asarray(bare.converged).any()
    assert bare.error_g is not None and np.isnan(bare.error_g).all()
