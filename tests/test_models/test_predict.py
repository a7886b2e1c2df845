"""predict(): one entry point for every model, JSON-able, with clear errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from models import MODELS, InadmissibleParameters, collapse, janssen_apparent_mass_g, overshoot, predict
from tests.helpers.vectors import load_vector

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n in ("elastic_coulomb", "ife_moc") else n
                                  for n in sorted(MODELS)])  # elastic_coulomb: a contact solve per point;
# ife_moc: the first call compiles its numba kernels (half a minute on a cold cache)
def test_every_model_predicts_finite_values_and_serialises(name: str) -> None:
    params = {p.name: p.start for p in MODELS[name].params if p.start is not None}
    pred = predict(name, params, mass_total_g=[0.0, 1.0, 50.0, 500.0], overload_g=20.0, **RIG)
    assert np.isfinite(pred.mass_apparent_g).all()
    assert pred.mass_apparent_g[0] == pytest.approx(20.0, abs=1e-9)  # M_e(0) = Q for every model
    json.dumps(pred.to_dict())


def test_janssen_k_and_m_inf_parametrisations_agree() -> None:
    a = predict("janssen", {"k": 0.65}, mass_total_g=[10, 100], **RIG)
    b = predict("janssen", {"m_inf_g": a.m_inf_g}, mass_total_g=[10, 100], **RIG)
    np.testing.assert_allclose(a.mass_apparent_g, b.mass_apparent_g, rtol=1e-14)
    np.testing.assert_allclose(a.mass_apparent_g, janssen_apparent_mass_g([10, 100], m_inf_g=a.m_inf_g), rtol=1e-14)
    assert a.derived["k"] == pytest.approx(0.65, rel=1e-12)


def test_osl_angles_parametrisation() -> None:
    a = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[30.0], **RIG)
    b = predict("osl", {"tau_deg": a.derived["tau_deg"], "psi_deg": a.derived["psi_deg"]}, mass_total_g=[30.0], **RIG)
    assert b.mass_apparent_g[0] == pytest.approx(a.mass_apparent_g[0], rel=1e-9)


def test_osl_tension_is_inadmissible_with_the_reason() -> None:
    with pytest.raises(InadmissibleParameters, match=r"tension at the wall \(mu_w\*eta2 = 1.0"):
        predict("osl", {"eta1": 0.55, "eta2": 2.5}, mass_total_g=[10.0], **RIG)


def test_unknown_model_and_parameters_are_named() -> None:
    with pytest.raises(ValueError, match="unknown model 'nope'; known models: elastic, elastic_coulomb, empirical, "
                                         "ife, ife_moc, janssen, osl"):
        predict("nope", {}, mass_total_g=[1.0], **RIG)
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['eta3'\]"):
        predict("osl", {"eta1": 0.5, "eta3": 1.0}, mass_total_g=[1.0], **RIG)


def test_osl_flags_unconverged_points_and_gives_the_valid_range() -> None:
    pred = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[10, 100, 450], **RIG)
    assert list(pred.converged) == [True, True, False]
    # M_e undefined from x = 7.64 for this row (docs/theory/osl.md, 'Validity depths')
    x_undefined = load_vector("osl_table1_closed_forms")["m_e_undefined_from_x"][0]
    assert pred.valid_up_to_mass_total_g <= x_undefined * pred.m_inf_g
    assert pred.warnings


def test_osl_overshoot_matches_the_reference_solver() -> None:
    # Q = M_inf gives max M_e / M_inf = 1.125 (row 1) at x ~ 0.6-0.7; 1.097 for row 4
    v = load_vector("osl_3d_table1")["overshoot"]
    for eta1, eta2, rho, expected in zip(v["eta1"], v["eta2"], v["density_g_cm3"], v["max_ratio"]):
        m_inf = predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=[0.0], density_g_cm3=rho,
                        diameter_cm=3.8, phi_w_deg=22).m_inf_g
        o = overshoot("osl", {"eta1": eta1, "eta2": eta2}, overload_g=m_inf, density_g_cm3=rho, diameter_cm=3.8,
                      phi_w_deg=22, mass_total_max_g=2 * m_inf)
        assert o.max_mass_apparent_g / m_inf == pytest.approx(expected, abs=1.5e-3)
        assert 0.55 < o.at_mass_total_g / m_inf < 0.75 and o.exceeds_overload_and_m_inf


def test_2d_overshoot_is_the_exact_value() -> None:
    # 2D, eta2 = 0, Q = M_inf: closed form (docs/theory/osl.md, 'The 2D slab and its exact solutions')
    v = load_vector("osl_2d_eta2_zero")["overshoot"]
    rig = dict(density_g_cm3=1.5, diameter_cm=3.8, phi_w_deg=22.0, dimension=2)
    m_inf = predict("osl", {"eta1": 0.55, "eta2": 0.0}, mass_total_g=[0.0], **rig).m_inf_g
    o = overshoot("osl", {"eta1": 0.55, "eta2": 0.0}, overload_g=m_inf, mass_total_max_g=m_inf, **rig)
    assert o.max_mass_apparent_g / m_inf == pytest.approx(v["max_ratio"], abs=1e-4)
    assert o.at_mass_total_g / m_inf == pytest.approx(v["at_x"], abs=2e-3)


def test_janssen_has_no_overshoot_and_collapses_exactly() -> None:
    o = overshoot("janssen", {"m_inf_g": 50.0}, overload_g=25.0, mass_total_max_g=300.0, **RIG)
    assert not o.exceeds_overload_and_m_inf
    m_t = np.linspace(1, 200, 9)
    q = np.array([10.0, 20.0, 40.0] * 3)
    m_e = predict("janssen", {"m_inf_g": 50.0}, mass_total_g=m_t, overload_g=q, **RIG).mass_apparent_g
    y = collapse("janssen", {"m_inf_g": 50.0}, mass_total_g=m_t, mass_apparent_g=m_e, overload_g=q, **RIG)
    np.testing.assert_allclose(y, np.exp(-m_t / 50.0), rtol=1e-12)
    with pytest.raises(ValueError, match="needs Q > 0"):
        collapse("janssen", {"m_inf_g": 50.0}, mass_total_g=[1.0], mass_apparent_g=[1.0], overload_g=0.0, **RIG)


def test_large_overload_up_to_ten_m_inf_stays_finite() -> None:
    pred = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=np.linspace(0, 150, 31), overload_g=529.0,
                   **RIG)
    assert np.isfinite(pred.mass_apparent_g).all()
    assert any("incompatible load" in w for w in pred.warnings)
    assert math.isfinite(pred.m_inf_g)


def test_ife_through_predict_matches_the_reference_numbers() -> None:
    # K_w(active) at (25, 22) deg (docs/theory/ife.md, 'Wall ratio'); slice M_inf = rho pi D^3 / (16 K_w mu_w)
    k_w = load_vector("ife")["wall_ratio"]["k_active"]
    pred = predict("ife", {"phi_deg": 25.0}, mass_total_g=[0.0, 1e4], **RIG)
    assert pred.derived["k_w"] == pytest.approx(k_w, abs=1e-4)
    expected = 1.51 * math.pi * 3.8**3 / (16 * k_w * math.tan(math.radians(22)))
    assert pred.m_inf_g == pytest.approx(expected, rel=2e-4)
    assert pred.mass_apparent_g[1] == pytest.approx(pred.m_inf_g, rel=1e-9)
    with pytest.raises(ValueError, match="ife needs phi_deg"):
        predict("ife", {}, mass_total_g=[1.0], **RIG)


def test_ife_rough_wall_is_clamped_with_a_warning() -> None:
    pred = predict("ife", {"phi_deg": 25.0, "phi_w_deg": 30.0}, mass_total_g=[50.0], **RIG)
    assert np.isfinite(pred.mass_apparent_g).all() and pred.derived["clamped"] == 1.0
    assert any("rougher than the grains" in w for w in pred.warnings)
