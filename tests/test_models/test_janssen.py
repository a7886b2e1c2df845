"""Janssen: the paper's Table 1 pairs, limits, and the ODE it comes from."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from models import TABLE1, janssen_apparent_mass_g, janssen_f0, janssen_fq, janssen_k, janssen_m_inf_g

RIG = dict(diameter_cm=3.8, phi_w_deg=22.0)


@pytest.mark.parametrize("row", TABLE1, ids=lambda r: f"rho={r.density_g_cm3}")
def test_table1_k_from_m_inf_rounds_to_the_published_k(row) -> None:
    k = janssen_k(m_inf_g=row.janssen_m_inf_g, density_g_cm3=row.density_g_cm3, **RIG)
    assert round(k, 2) == pytest.approx(row.janssen_k, abs=1e-9)


@pytest.mark.parametrize("row", TABLE1, ids=lambda r: f"rho={r.density_g_cm3}")
def test_table1_m_inf_from_k_is_inside_the_rounding_of_k(row) -> None:
    # K is printed to 2 decimals: M_inf(K +- 0.005) must bracket the printed M_inf.
    lo = janssen_m_inf_g(k=row.janssen_k + 0.005, density_g_cm3=row.density_g_cm3, **RIG)
    hi = janssen_m_inf_g(k=row.janssen_k - 0.005, density_g_cm3=row.density_g_cm3, **RIG)
    assert lo <= row.janssen_m_inf_g <= hi


def test_m_inf_closed_form_first_row() -> None:
    # rho pi D^3 / (16 K tan 22deg), written out by hand.
    expected = 1.51 * math.pi * 3.8**3 / (16 * 0.65 * math.tan(math.radians(22)))
    assert janssen_m_inf_g(k=0.65, density_g_cm3=1.51, **RIG) == pytest.approx(expected, rel=1e-14)


def test_2d_m_inf_is_rho_d2_over_2k_mu() -> None:
    m = janssen_m_inf_g(k=0.5, density_g_cm3=1.5, diameter_cm=2.0, phi_w_deg=45.0, dimension=2)
    assert m == pytest.approx(1.5 * 4.0 / (2 * 0.5 * 1.0), rel=1e-12)


def test_k_and_m_inf_are_inverse() -> None:
    for k in (0.1, 0.65, 3.0):
        m = janssen_m_inf_g(k=k, density_g_cm3=1.53, **RIG)
        assert janssen_k(m_inf_g=m, density_g_cm3=1.53, **RIG) == pytest.approx(k, rel=1e-13)


def test_apparent_mass_solves_the_slice_ode() -> None:
    # Independent reference: integrate dM_e/dM_t = 1 - M_e/M_inf numerically.
    m_inf, q = 50.0, 30.0
    sol = solve_ivp(lambda _t, y: 1.0 - y / m_inf, (0, 300), [q], rtol=1e-11, atol=1e-12,
                    dense_output=True)
    m_t = np.linspace(0, 300, 31)
    got = janssen_apparent_mass_g(m_t, m_inf_g=m_inf, overload_g=q)
    np.testing.assert_allclose(got, sol.sol(m_t)[0], rtol=1e-8)


def test_small_x_is_exact_and_large_x_saturates() -> None:
    x = np.array([0.0, 1e-12, 1e-6, 50.0])
    f0 = janssen_f0(x)
    assert f0[0] == 0.0 and f0[1] == pytest.approx(1e-12, rel=1e-12)
    assert f0[2] == pytest.approx(1e-6 - 0.5e-12, rel=1e-12)
    assert f0[3] == 1.0 and janssen_fq(x)[3] == pytest.approx(math.exp(-50), rel=1e-12)


def test_flat_when_overload_equals_m_inf() -> None:
    m = janssen_apparent_mass_g(np.linspace(0, 500, 101), m_inf_g=40.0, overload_g=40.0)
    np.testing.assert_allclose(m, 40.0, rtol=1e-13)


def test_no_wall_friction_limit_is_finite_and_hydrostatic() -> None:
    m = janssen_apparent_mass_g([0.0, 1.0, 100.0], m_inf_g=1e300, overload_g=5.0)
    np.testing.assert_allclose(m, [5.0, 6.0, 105.0], rtol=1e-12)


@pytest.mark.parametrize("bad, match", [
    (dict(k=0.0), "k=0 must be > 0"),
    (dict(k=-1.0), "k=-1 must be > 0"),
    (dict(k=0.65, phi_w_deg=95.0), r"phi_w_deg=95 deg is outside \(0, 90\) deg"),
    (dict(k=0.65, diameter_cm=float("nan")), "diameter_cm=nan must be a finite number cm"),
])
def test_bad_input_names_value_range_and_unit(bad, match) -> None:
    args = dict(density_g_cm3=1.51, **RIG) | bad
    with pytest.raises(ValueError, match=match):
        janssen_m_inf_g(**args)


def test_negative_mass_is_rejected() -> None:
    with pytest.raises(ValueError, match=r"mass_total_g\[1\]=-1.0 g must be finite and >= 0"):
        janssen_apparent_mass_g([1.0, -1.0], m_inf_g=50.0)
