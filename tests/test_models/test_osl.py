"""OSL against independent references: closed forms, the vectors of tests/data/reference (each names
its source: closed forms or independent solvers), a tracer written here, a second solver, limits
and the global balance.  Theory: docs/theory/osl.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models import (
    TABLE1,
    InadmissibleParameters,
    angles_from_eta,
    eta_from_angles,
    osl2d_exact_f,
    osl_curve,
    osl_m_inf_g,
    osl_validity,
)
from models.osl.lattice import march
from models.osl.params import characteristics
from tests.helpers.vectors import load_vector

MU = math.tan(math.radians(22.0))
SET1 = dict(eta1=0.55, eta2=1.03)


# --- 2D -------------------------------------------------------------------------------------

def test_2d_exact_solution_matches_the_closed_form_vector() -> None:
    v = load_vector("osl_2d_eta2_zero")  # closed form, 4 digits
    x, f0_ref, fq_ref = v["x"], v["f0"], v["fq"]
    f0, fq = osl2d_exact_f(x, eta1=v["eta1"], mu_w=math.tan(math.radians(v["phi_w_deg"])))
    # half a unit of the 4th digit; fQ(2) = 0.132151 is printed 0.1321 there (1.5e-6 past rounding)
    np.testing.assert_allclose(f0, f0_ref, atol=5.2e-5)
    np.testing.assert_allclose(fq, fq_ref, atol=5.2e-5)


def test_2d_exact_first_crossing_and_resonance_closed_forms() -> None:
    m = MU * math.sqrt(0.55)
    r = (1 - m) / (1 + m)
    x = np.linspace(0, 2 * m, 9)
    f0, fq = osl2d_exact_f(x, eta1=0.55, mu_w=MU)
    np.testing.assert_allclose(f0, x - x**2 / (2 * (1 + m)), atol=1e-14)
    np.testing.assert_allclose(fq, 1 - x / (1 + m), atol=1e-14)
    # with Q = M_inf the humps have height r^n (1-r)^2 / (4 (1+r)) at x = (2n+1) m
    for n in range(4):
        f0, fq = osl2d_exact_f([(2 * n + 1) * m], eta1=0.55, mu_w=MU)
        assert f0[0] + fq[0] - 1 == pytest.approx(r**n * (1 - r) ** 2 / (4 * (1 + r)), abs=1e-13)


def test_2d_lattice_is_exact_for_eta2_zero() -> None:
    x = np.linspace(0, 50, 401)
    c = osl_curve(x, eta1=0.55, eta2=0.0, mu_w=MU, dimension=2, resolution=16)
    f0, fq = osl2d_exact_f(x, eta1=0.55, mu_w=MU)
    np.testing.assert_allclose(c.f0, f0, atol=1e-12)
    np.testing.assert_allclose(c.fq, fq, atol=1e-12)
    assert c.f0_converged.all() and c.fq_converged.all()


def _slab_gravity_load_g_cm(depth_over_r: np.ndarray, n: int = 128) -> np.ndarray:
    c = osl_curve(depth_over_r / _m_inf_2d(), eta1=0.55, eta2=1.03, mu_w=MU, dimension=2, resolution=n)
    # f0 * M_inf in units of 2 rho R^2 -> g/cm with rho = 1.51, R = 1.9
    return c.f0 * _m_inf_2d() * 2 * 1.51 * 1.9**2


def _m_inf_2d() -> float:
    return (1 / MU - 0.5 * 1.03) / 0.55


def test_2d_general_eta2_gravity_matches_the_tracer_vector() -> None:
    v = load_vector("osl_2d_tracer")  # exact recursive tracer, F per cm of slab in g/cm
    h_over_r = np.array(v["depth_over_radius"], dtype=float)
    np.testing.assert_allclose(_slab_gravity_load_g_cm(h_over_r), v["load_gravity_g_cm"], atol=6e-5)
    m_inf_g_cm = osl_m_inf_g(eta1=0.55, eta2=1.03, density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22, dimension=2)
    assert m_inf_g_cm == pytest.approx(v["load_deep_g_cm"], abs=5e-5)


def _traced_overload_fq(h: float, eta1: float, eta2: float, mu_w: float, n_x: int = 20000) -> float:
    """Independent 2D overload solution (rho = 0, q = 1, R = 1) by backward tracing.

    The method of docs/theory/osl.md, 'The 2D slab and its exact solutions', written here again.

    With no gravity each Riemann variable keeps its value along its characteristic except for the
    factor rho_w at each wall reflection; the axis reflects with factor 1.  Integrate P over the
    half-width by the midpoint rule (the jumps cost O(1/n_x)).
    """
    ch = characteristics(eta1, eta2)
    cp, am = ch.c_plus, ch.c_minus_abs
    rho_w = (1 - mu_w * cp) / (1 + mu_w * am)

    def w_minus(x: float, z: float) -> float:  # value of w- at (x, z); w- travels inward
        z_wall = z - (1 - x) / am
        return eta1 if z_wall < 0 else rho_w * w_plus(1.0, z_wall)

    def w_plus(x: float, z: float) -> float:  # w+ travels outward from the axis
        z_axis = z - x / cp
        return eta1 if z_axis < 0 else w_minus(0.0, z_axis)

    xs = (np.arange(n_x) + 0.5) / n_x
    total = 0.0
    for x in xs:
        wp, wm = w_plus(x, h), w_minus(x, h)
        total += (cp * wm + am * wp) / (eta1 * (cp + am))  # P from the Riemann variables
    return total / n_x  # int_0^1 P dx / q = fQ (2D)


@pytest.mark.parametrize("h_over_r", [1.0, 2.0, 3.0, 5.0, 8.0])
def test_2d_fq_from_wall_shear_equals_a_direct_overload_solution(h_over_r: float) -> None:
    # fQ = f0' = 1 - S_wall / (rho g R) (docs/theory/osl.md, 'Overload from gravity') against the
    # traced overload problem.
    c = osl_curve([h_over_r / _m_inf_2d()], eta1=0.55, eta2=1.03, mu_w=MU, dimension=2, resolution=64)
    assert c.fq[0] == pytest.approx(_traced_overload_fq(h_over_r, 0.55, 1.03, MU), abs=2e-4)


def test_2d_overload_column_of_the_tracer_vector() -> None:
    # rho = 0, q = 1 g/cm2: F = 2 R q fQ with R = 1.9 cm (the source's marcher: <= 0.05%)
    v = load_vector("osl_2d_tracer")
    expected = np.array(v["load_overload_g_cm"])
    h_over_r = np.array(v["depth_over_radius"][: len(expected)], dtype=float)
    c = osl_curve(h_over_r / _m_inf_2d(), eta1=0.55, eta2=1.03, mu_w=MU, dimension=2, resolution=64)
    np.testing.assert_allclose(3.8 * c.fq, expected, rtol=5e-4, atol=1e-4)


# --- 3D -------------------------------------------------------------------------------------

def test_3d_eta2_zero_vector() -> None:
    v = load_vector("osl_3d_eta2_zero")  # independent first-order solver, converged to ~1e-4
    x, f0_ref, fq_ref = v["x"], v["f0"], v["fq"]
    c = osl_curve(x, eta1=v["eta1"], eta2=v["eta2"], mu_w=MU)
    np.testing.assert_allclose(c.f0, f0_ref, atol=2e-4)
    np.testing.assert_allclose(c.fq, fq_ref, atol=3e-4)


def test_3d_table1_row1_vector_within_reported_errors() -> None:
    # independent second-order lattice solver + modal series, errors < 1e-9, printed to 4 digits
    v = load_vector("osl_3d_table1")["row1"]
    x, f0_ref, fq_ref = np.array(v["x"]), np.array(v["f0"]), np.array(v["fq"])
    c = osl_curve(x, **SET1, mu_w=MU)
    rounding = 5e-5
    assert np.all(np.abs(c.f0 - f0_ref) <= rounding + c.f0_error)
    assert np.all(np.abs(c.fq - fq_ref) <= rounding + c.fq_error)
    # and where a value is flagged converged, it really is within the tolerance
    assert np.all(np.abs(c.f0 - f0_ref)[c.f0_converged] <= rounding + c.tolerance)
    assert np.all(np.abs(c.fq - fq_ref)[c.fq_converged] <= rounding + c.tolerance)
    # x = 2 sits next to the first singular depth x1 = 2.019: fQ there must not claim convergence
    assert not c.fq_converged[6]


def test_3d_rows_2_to_4_at_x1() -> None:
    v = load_vector("osl_3d_table1")["rows_2_to_4_at_x1"]
    assert [r.density_g_cm3 for r in TABLE1[1:]] == v["density_g_cm3"]
    for row, f0_ref, fq_ref in zip(TABLE1[1:], v["f0"], v["fq"]):
        c = osl_curve([1.0], eta1=row.eta1, eta2=row.eta2, mu_w=MU)
        assert c.f0[0] == pytest.approx(f0_ref, abs=6e-4)
        assert c.fq[0] == pytest.approx(fq_ref, abs=6e-4)


def test_3d_small_x_follows_the_light_cone_expansion() -> None:
    # f0 = x - c2 x^2 + O(x^3) and fQ'(0), row 1 (docs/theory/osl.md, 'Small depths')
    v = load_vector("osl_3d_table1")["row1"]
    x = np.array([1e-3, 2e-3, 4e-3])
    c = osl_curve(x, **SET1, mu_w=MU, resolution=256)
    c2 = (x - c.f0) / x**2
    assert c2[0] == pytest.approx(v["c2"], abs=2e-3)
    slope = (c.fq - 1.0) / x
    assert slope[0] == pytest.approx(v["fq_slope_at_0"], abs=3e-3)
    assert osl_curve([0.0], **SET1, mu_w=MU).f0[0] == 0.0


@pytest.mark.parametrize("eta2", [-0.5, 0.0, 0.3])
def test_3d_converges_to_the_closed_form_deep_asymptote(eta2: float) -> None:
    c = osl_curve([40.0], eta1=0.55, eta2=eta2, mu_w=MU, resolution=64)
    assert c.f0[0] == pytest.approx(1.0, abs=1e-4)
    assert abs(c.fq[0]) < 1e-4


def test_deep_asymptote_closed_form_table1() -> None:
    v = load_vector("osl_table1_closed_forms")
    got = [osl_m_inf_g(eta1=e1, eta2=e2, density_g_cm3=rho, diameter_cm=v["diameter_cm"], phi_w_deg=v["phi_w_deg"])
           for e1, e2, rho in zip(v["eta1"], v["eta2"], v["density_g_cm3"])]
    np.testing.assert_allclose(got, v["m_inf_g"], atol=0.05)


@pytest.mark.parametrize("eta2", [-0.5, 0.0, 0.3, 1.03])
def test_3d_global_mass_balance(eta2: float) -> None:
    # base integral of sigma_zz vs M_t - wall shear integral, at probe depths in the bounded range
    c = osl_curve(np.linspace(0, 3, 7), eta1=0.55, eta2=eta2, mu_w=MU, resolution=64)
    assert c.balance_residual is not None and c.balance_residual < 2e-4


@pytest.mark.parametrize("eta2", [-0.5, 0.0, 0.3])
def test_3d_lattice_agrees_with_the_grid_solver(eta2: float) -> None:
    # second method: first-order semi-Lagrangian grid solver (axis_length ~ 0 selects it)
    x = np.array([0.25, 0.5, 1.0, 1.5, 2.5])
    lattice = osl_curve(x, eta1=0.55, eta2=eta2, mu_w=MU, resolution=128)
    grid = osl_curve(x, eta1=0.55, eta2=eta2, mu_w=MU, resolution=400, axis_length_r=1e-12)
    assert grid.solver == "grid-regularised"
    np.testing.assert_allclose(grid.f0, lattice.f0, atol=2e-5)
    np.testing.assert_allclose(grid.fq, lattice.fq, atol=5e-5)


def test_3d_lattice_is_second_order() -> None:
    ch = characteristics(0.55, 0.3)
    z = 3.0

    def m_at(n: int) -> float:
        h, s, *_ = march(0.55, ch.c_plus, ch.c_minus_abs, MU, True, n, z + 0.5, np.zeros(0), np.zeros(0),
                         np.zeros(0))
        k = int(round(z / h * 0 + (ch.round_trip_depth / h)))  # wall node at depth Z (a front return)
        m = np.concatenate([[0.0], np.cumsum(h * (1 - (s[1:] + s[:-1])))])
        return m[k]

    ref = m_at(1024)
    errors = [abs(m_at(n) - ref) for n in (32, 64, 128)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(1.8 < p < 2.3 for p in orders), orders


def test_singular_depths_match_the_closed_form_vector() -> None:
    v = load_vector("osl_table1_closed_forms")  # docs/theory/osl.md, 'Validity depths'
    assert [r.density_g_cm3 for r in TABLE1] == v["density_g_cm3"]
    expected = zip(v["x1"], v["x2"], v["x3"], v["field_unbounded_from_x"], v["m_e_undefined_from_x"])
    for row, exp in zip(TABLE1, expected):
        v = osl_validity(row.eta1, row.eta2, phi_w_deg=22, density_g_cm3=row.density_g_cm3, diameter_cm=3.8)
        got = [m / v.m_inf_g for m in v.singular_mass_total_g]
        np.testing.assert_allclose(got, exp[:3], atol=1.5e-3)
        assert v.field_unbounded_from_mass_total_g / v.m_inf_g == pytest.approx(exp[3], abs=6e-3)
        assert v.undefined_from_mass_total_g / v.m_inf_g == pytest.approx(exp[4], abs=6e-3)


def test_well_posed_cases_have_no_singular_depth() -> None:
    for eta2 in (-0.5, 0.0):
        v = osl_validity(0.55, eta2, phi_w_deg=22, density_g_cm3=1.5, diameter_cm=3.8)
        assert math.isinf(v.undefined_from_mass_total_g) and v.singular_mass_total_g == ()


def test_beyond_the_undefined_depth_values_are_flagged_not_invented() -> None:
    x = np.array([1.0, 7.0, 8.0, 20.0, 50.0])
    c = osl_curve(x, **SET1, mu_w=MU)
    assert np.isfinite(c.f0).all() and np.isfinite(c.fq).all()
    assert not c.f0_converged[2:].any() and not c.fq_converged[2:].any()
    assert c.f0_converged[0]
    assert c.f0_converged_to_x <= 7.64 + 1e-9 and c.fq_converged_to_x <= 3.61 + 1e-9
    assert any("undefined" in w for w in c.warnings)


# --- parameters and hard cases --------------------------------------------------------------

def test_angles_of_table1() -> None:
    # chains along the inward characteristic (docs/theory/osl.md, 'Chain angles')
    v = load_vector("osl_table1_closed_forms")
    taus, psis = v["tau_deg"], v["psi_deg"]
    for row, tau_ref, psi_ref in zip(TABLE1, taus, psis):
        tau, psi = angles_from_eta(row.eta1, row.eta2)
        assert tau == pytest.approx(tau_ref, abs=0.06) and psi == pytest.approx(psi_ref, abs=0.06)
        e1, e2 = eta_from_angles(tau, psi)
        assert e1 == pytest.approx(row.eta1, rel=1e-12) and e2 == pytest.approx(row.eta2, rel=1e-12)


def test_eta2_to_zero_is_continuous() -> None:
    x = np.linspace(0, 4, 41)
    at_zero = osl_curve(x, eta1=0.55, eta2=0.0, mu_w=MU)
    for eps in (1e-9, -1e-9):
        near = osl_curve(x, eta1=0.55, eta2=eps, mu_w=MU)
        np.testing.assert_allclose(near.f0, at_zero.f0, atol=1e-7)
        np.testing.assert_allclose(near.fq, at_zero.fq, atol=1e-7)
    assert angles_from_eta(0.55, 1e-12)[1] == pytest.approx(angles_from_eta(0.55, 0.0)[1], abs=1e-9)


def test_negative_eta2_is_stable_and_less_screened_at_depth() -> None:
    c = osl_curve(np.linspace(0, 50, 101), eta1=0.55, eta2=-0.8, mu_w=MU)
    assert c.f0_converged.all() and np.isfinite(c.fq).all()
    m_inf = osl_m_inf_g(eta1=0.55, eta2=-0.8, density_g_cm3=1.5, diameter_cm=3.8, phi_w_deg=22)
    janssen_same_k = 1.5 * math.pi * 3.8**3 / (16 * 0.55 * MU)
    assert m_inf > janssen_same_k


@pytest.mark.parametrize("eta2", [0.999 / MU, 0.9999 / MU])
def test_wall_tension_limit_from_below_is_a_valid_result(eta2: float) -> None:
    c = osl_curve(np.linspace(0, 3, 13), eta1=0.55, eta2=eta2, mu_w=MU)
    assert np.isfinite(c.f0).all() and np.isfinite(c.fq).all() and c.f0[0] == 0.0


@pytest.mark.parametrize("eta2", [1.0 / MU, 1.2 / MU, 2.0 / MU])
def test_wall_tension_is_inadmissible(eta2: float) -> None:
    with pytest.raises(InadmissibleParameters, match="inadmissible: tension"):
        osl_curve([1.0], eta1=0.55, eta2=eta2, mu_w=MU)


@pytest.mark.parametrize("eta1, eta2", [(0.0, 0.5), (-0.2, 0.1), (-1.0, 0.5), (float("nan"), 0.5)])
def test_ill_posed_or_elliptic_closure_is_rejected(eta1: float, eta2: float) -> None:
    with pytest.raises(ValueError, match="eta1"):
        osl_curve([1.0], eta1=eta1, eta2=eta2, mu_w=MU)


def test_tiny_eta1_stays_finite_with_the_right_asymptote() -> None:
    # M_inf ~ 1/eta1; the curve in x is unchanged in shape and finite
    c = osl_curve(np.linspace(0, 3, 31), eta1=1e-4, eta2=0.5, mu_w=MU)
    assert np.isfinite(c.f0).all() and np.isfinite(c.fq).all()
    ratio = osl_m_inf_g(eta1=1e-4, eta2=0.5, density_g_cm3=1.5, diameter_cm=3.8, phi_w_deg=22) / osl_m_inf_g(
        eta1=1e-2, eta2=0.5, density_g_cm3=1.5, diameter_cm=3.8, phi_w_deg=22)
    assert ratio == pytest.approx(100.0, rel=1e-12)


def test_large_overload_is_flagged_incompatible() -> None:
    c = osl_curve(np.linspace(0, 3, 31), **SET1, mu_w=MU, overloads_over_m_inf=[10.0])
    assert c.tension[0].incompatible and c.tension[0].bulk_min_sigma_zz < 0


def test_regularisation_is_recorded_converged_and_mild_at_small_x() -> None:
    x = np.array([0.25, 0.5, 1.0, 1.5])
    plain = osl_curve(x, **SET1, mu_w=MU)
    ell = 0.2 / 1.9  # one grain diameter
    a = osl_curve(x, **SET1, mu_w=MU, resolution=100, axis_length_r=ell)
    b = osl_curve(x, **SET1, mu_w=MU, resolution=200, axis_length_r=ell)
    assert a.axis_length_r == ell and any("regularisation" in w for w in a.warnings)
    np.testing.assert_allclose(a.f0, b.f0, atol=2e-4)  # grid-converged
    np.testing.assert_allclose(b.f0, plain.f0, atol=4e-3)  # docs/theory/osl.md, 'Axis focusing': <= 0.004 for x <= 1.5
    np.testing.assert_allclose(b.fq, plain.fq, atol=5e-3)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(
    eta1=st.floats(0.05, 5.0),
    eta2_frac=st.floats(-1.0, 0.99),
    phi_w=st.floats(5.0, 40.0),
    dimension=st.sampled_from([2, 3]),
)
@pytest.mark.slow
def test_property_finite_and_physical_over_the_admissible_domain(eta1, eta2_frac, phi_w, dimension) -> None:
    mu = math.tan(math.radians(phi_w))
    eta2 = eta2_frac / mu  # spans (-1/mu, 0.99/mu): mu*eta2 < 1
    x = np.array([0.0, 1e-6, 0.1, 0.5, 1.0, 2.0, 5.0, 50.0])
    c = osl_curve(x, eta1=eta1, eta2=eta2, mu_w=mu, dimension=dimension, resolution=32)
    for arr in (c.f0, c.fq, c.f0_error, c.fq_error):
        assert np.isfinite(arr).all()
    assert c.f0[0] == 0.0 and c.fq[0] == pytest.approx(1.0, abs=1e-12)
    # with the friction pointing up the wall only ever carries weight: M_e <= M_t
    ok = c.f0_converged
    assert np.all(c.f0[ok] <= x[ok] + 1e-6)


# --- the stress field -----------------------------------------------------------------------

@pytest.mark.parametrize("eta2", [-0.5, 0.0])
def test_field_reaches_the_closed_form_deep_state(eta2: float) -> None:
    # docs/theory/osl.md, 'Deep asymptote' (rho g = R = 1):
    # sigma_zz = (R/mu_w - eta2 r)/(2 eta1), sigma_rz = r/2, sigma_rr = R/(2 mu_w)
    from models import osl_field

    f = osl_field([80.0], eta1=0.55, eta2=eta2, mu_w=MU, resolution=64)
    np.testing.assert_allclose(f.sigma_zz[0], (1 / MU - eta2 * f.r) / (2 * 0.55), rtol=2e-4)
    np.testing.assert_allclose(f.sigma_rz[0], f.r / 2, atol=2e-4)
    np.testing.assert_allclose(f.sigma_rr[0], 1 / (2 * MU), rtol=2e-4)


def test_field_above_the_corner_characteristic_is_hydrostatic() -> None:
    # the top corner's influence travels inward along c-: above r = 1 - |c-| z nothing has felt the wall
    from models import osl_field

    ch = characteristics(0.55, 1.03)
    z = 0.4
    f = osl_field([z], **SET1, mu_w=MU, resolution=128, overload_over_m_inf=0.7)
    inside = f.r < 1 - ch.c_minus_abs * z - 0.02
    m_inf = (0.5 / MU - 1.03 / 3) / 0.55
    np.testing.assert_allclose(f.sigma_zz[0, inside], z + 0.7 * m_inf, rtol=1e-10)  # rho g z + q
    np.testing.assert_allclose(f.sigma_rz[0, inside], 0.0, atol=1e-10)


def test_field_is_refused_where_it_is_unbounded() -> None:
    from models import osl_field

    f = osl_field([1.0, 80.0], eta1=0.55, eta2=0.3, mu_w=MU, resolution=32)
    assert list(f.z) == [1.0] and any("unbounded" in w for w in f.warnings)
