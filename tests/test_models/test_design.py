"""models.design: the planner's information arithmetic against closed forms and a second method."""

from __future__ import annotations

import math

import numpy as np
import pytest

import models
from models.design import (
    MIN_FILLS_FOR_OWN_SPREAD,
    DesignPoint,
    ModelFit,
    Targets,
    candidate_grid,
    point_delta_g,
    propose_fills,
    spread_line,
)

COLUMN = dict(density_g_cm3=1.56, diameter_cm=3.8, phi_w_deg=22.0)
M_INF_G = 45.0


def janssen_g(m_t: float) -> float:
    """M_e of Janssen, written out here: M_inf (1 - e^-x), x = M_t / M_inf."""
    return M_INF_G * (1.0 - math.exp(-m_t / M_INF_G))


def dme_dminf(m_t: float) -> float:
    """d M_e / d M_inf of Janssen in closed form: 1 - e^-x - x e^-x."""
    x = m_t / M_INF_G
    return 1.0 - math.exp(-x) - x * math.exp(-x)


def janssen_points(fills: int = 8) -> list[DesignPoint]:
    return [DesignPoint(m, 0.0, janssen_g(m), fills, 0.1 + 0.01 * janssen_g(m)) for m in (10.0, 30.0, 60.0, 120.0)]


def test_precision_gain_matches_the_closed_form_fisher_information() -> None:
    points = janssen_points()
    plan = propose_fills(points, reference=ModelFit("janssen", {"m_inf_g": M_INF_G}, ("m_inf_g",)), rivals=[],
                         candidates=[(20.0, 0.0), (90.0, 0.0), (170.0, 0.0)], fills_per_proposal=4,
                         time_per_fill_s=600.0, count=3, **COLUMN)
    fisher = sum(p.fills * dme_dminf(p.mass_total_g) ** 2 / p.delta_g**2 for p in points)
    assert plan.current["m_inf_g_stderr"] == pytest.approx(fisher**-0.5, rel=1e-3)
    # the dispersion line (the data lie on one with a, b > 0), by numpy's own weighted polynomial fit
    b, a = np.polyfit([p.mass_apparent_g for p in points], [p.delta_g for p in points], 1,
                      w=[math.sqrt(p.fills - 1) for p in points])
    assert plan.spread_line_g == pytest.approx((a, b), rel=1e-9, abs=1e-12)
    for prop in plan.proposals:
        delta = a + b * janssen_g(prop.mass_total_g)
        after = (fisher + 4 * dme_dminf(prop.mass_total_g) ** 2 / delta**2) ** -0.5
        assert prop.expected_gain["m_inf_g_stderr_after"] == pytest.approx(after, rel=1e-3)
        assert prop.expected_gain["ellipse_area_ratio"] == pytest.approx(after / fisher**-0.5, rel=1e-3)
        assert prop.bench_time_s == 4 * 600.0
    # the deepest column carries the most information on M_inf, so it ranks first
    assert plan.proposals[0].mass_total_g == 170.0


def test_current_osl_error_agrees_with_the_fit_linearised_error() -> None:
    eta1, eta2 = models.osl_parameters_at(COLUMN["density_g_cm3"])
    masses = np.array([11.0, 20.0, 35.0, 60.0, 90.0, 130.0, 180.0])
    m_e = models.predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=masses, **COLUMN).mass_apparent_g
    points = [DesignPoint(float(m), 0.0, float(v), 10, 0.2 + 0.01 * v) for m, v in zip(masses, m_e)]
    delta = np.array([p.delta_g for p in points])
    # both take the derivatives the same way (models.fitting.model_jacobian_g), the fit with its own
    # points' errors; test_planner_derivatives_agree_with_a_converged_reference checks them independently
    fit = models.fit_model("osl", masses, m_e, delta, sigma_g=delta / math.sqrt(10), resolution=128, **COLUMN)
    plan = propose_fills(points, reference=ModelFit("osl", fit.params, fit.free), rivals=[],
                         candidates=[(50.0, 0.0)], time_per_fill_s=600.0, **COLUMN)
    for name in ("eta1", "eta2"):
        assert plan.current[f"{name}_stderr"] == pytest.approx(fit.stderr[name], rel=0.02)


def _osl_derivatives_at_1024(params: dict, masses: np.ndarray) -> np.ndarray:
    """d M_e / d (eta1, eta2) by central differences (step 1e-4) of predict at resolution 1024."""
    cols = []
    for name in ("eta1", "eta2"):
        h = 1e-4 * abs(params[name])
        up, down = ({**params, name: params[name] + s * h} for s in (1.0, -1.0))
        cols.append((models.predict("osl", up, mass_total_g=masses, resolution=1024, **COLUMN).mass_apparent_g
                     - models.predict("osl", down, mass_total_g=masses, resolution=1024, **COLUMN).mass_apparent_g)
                    / (2.0 * h))
    return np.column_stack(cols)


def test_planner_derivatives_agree_with_a_converged_reference() -> None:
    # the deepest points sit just past OSL's first and second front returns, where derivatives at
    # predict's resolution (128) put eta2's error 6 % low (0.0141 against 0.0150) though the values converge
    params = dict(zip(("eta1", "eta2"), models.osl_parameters_at(COLUMN["density_g_cm3"])))
    masses = np.array([11.0, 20.0, 35.0, 60.0, 90.0, 130.0, 180.0])
    m_e = models.predict("osl", params, mass_total_g=masses, **COLUMN).mass_apparent_g
    points = [DesignPoint(float(m), 0.0, float(v), 10, 0.2 + 0.01 * v) for m, v in zip(masses, m_e)]
    plan = propose_fills(points, reference=ModelFit("osl", params, ("eta1", "eta2")), rivals=[],
                         candidates=[(50.0, 0.0), (150.0, 0.0), (200.0, 0.0)], time_per_fill_s=600.0, **COLUMN)
    jac = _osl_derivatives_at_1024(params, masses)
    weights = np.array([p.fills / p.delta_g**2 for p in points])
    fisher = (jac * weights[:, None]).T @ jac
    ref = np.sqrt(np.diag(np.linalg.inv(fisher)))
    assert plan.current["eta1_stderr"] == pytest.approx(ref[0], rel=0.01)
    assert plan.current["eta2_stderr"] == pytest.approx(ref[1], rel=0.01)
    a, b = plan.spread_line_g
    for prop in plan.proposals:  # 5 fills at the candidate, its Delta from the dispersion line
        (g,) = _osl_derivatives_at_1024(params, np.array([prop.mass_total_g]))
        me = models.predict("osl", params, mass_total_g=[prop.mass_total_g], **COLUMN).mass_apparent_g[0]
        added = fisher + prop.fills * np.outer(g, g) / (a + b * me) ** 2
        after = math.sqrt(np.linalg.inv(added)[1, 1])
        assert prop.expected_gain["eta2_stderr_after"] == pytest.approx(after, rel=0.01)


def test_an_identical_rival_gains_nothing_and_a_different_one_gains_where_they_differ() -> None:
    points = janssen_points()
    ref = ModelFit("janssen", {"m_inf_g": M_INF_G}, ("m_inf_g",))
    twin = propose_fills(points, reference=ref, rivals=[ref], candidates=[(20.0, 0.0), (150.0, 0.0)],
                         time_per_fill_s=60.0, count=2, **COLUMN)
    assert twin.current["delta_bic_janssen"] == pytest.approx(0.0, abs=1e-9)
    assert all(p.expected_gain["delta_bic_janssen"] == pytest.approx(0.0, abs=1e-12) for p in twin.proposals)
    # a rival saturating at a larger M_inf differs most at depth, least where both carry ~M_t
    other = ModelFit("empirical", {"m_inf_g": 1.3 * M_INF_G, "m_b_g": 0.0}, ("m_inf_g", "m_b_g"))
    plan = propose_fills(points, reference=ref, rivals=[other], candidates=[(5.0, 0.0), (150.0, 0.0)],
                         time_per_fill_s=60.0, count=2, **COLUMN)
    gain = {p.mass_total_g: p.expected_gain["delta_bic_empirical"] for p in plan.proposals}
    assert gain[150.0] > 10 * gain[5.0] > 0.0


def test_targets_already_met_leave_nothing_to_gain() -> None:
    points = janssen_points(fills=50)
    plan = propose_fills(points, reference=ModelFit("janssen", {"m_inf_g": M_INF_G}, ("m_inf_g",)), rivals=[],
                         candidates=[(20.0, 0.0), (90.0, 0.0)], time_per_fill_s=60.0,
                         targets=Targets({"m_inf_g": 10.0}), **COLUMN)
    assert all(p.score_per_hour == 0.0 for p in plan.proposals)


def test_candidates_respect_the_piston_limit_and_the_model_validity() -> None:
    grid = candidate_grid([10.0, 40.0, 100.0], [0.0, 50.0], overload_mass_total_max_g=40.0)
    assert (100.0, 50.0) not in grid and (100.0, 0.0) in grid and (40.0, 50.0) in grid
    eta1, eta2 = models.osl_parameters_at(1.51)
    column = {**COLUMN, "density_g_cm3": 1.51}
    ref = ModelFit("osl", {"eta1": eta1, "eta2": eta2}, ("eta1", "eta2"))
    masses = [10.0, 40.0, 80.0, 400.0, 2000.0]
    points = [DesignPoint(m, 0.0, float(v), 5, 0.3) for m, v in zip(
        masses[:3], models.predict("osl", ref.params, mass_total_g=masses[:3], **column).mass_apparent_g)]
    plan = propose_fills(points, reference=ref, rivals=[], candidates=[(m, 0.0) for m in masses],
                         time_per_fill_s=60.0, count=10, **column)
    ok = models.predict("osl", ref.params, mass_total_g=masses, **column).converged
    assert not ok.all(), "the test needs a candidate past OSL's validity depths"
    proposed = {p.mass_total_g for p in plan.proposals}
    assert proposed == {m for m, good in zip(masses, ok) if good}


def test_single_fills_do_not_move_the_line_and_sparse_points_take_their_spread_from_it() -> None:
    rich = janssen_points(fills=MIN_FILLS_FOR_OWN_SPREAD)
    line = spread_line([*rich, DesignPoint(200.0, 0.0, 44.0, 1, 0.0)])
    assert line == pytest.approx(spread_line(rich))
    sparse = DesignPoint(200.0, 0.0, 44.0, 2, 5.0)
    assert point_delta_g(sparse, line) == pytest.approx(line[0] + line[1] * 44.0)


def test_the_spread_line_never_goes_below_zero() -> None:
    # spreads that a free line would fit with a negative intercept: the shortest column gets a = 0, not 1 mg
    points = [DesignPoint(m, 0.0, me, 6, d) for m, me, d in ((5.0, 5.0, 0.01), (40.0, 30.0, 0.6), (90.0, 42.0, 0.9))]
    a, b = spread_line(points)
    assert a >= 0.0 and b > 0.0
    assert point_delta_g(DesignPoint(5.0, 0.0, 5.0, 1, 0.0), (a, b)) > 0.05


def test_bad_input_is_named() -> None:
    ref = ModelFit("janssen", {"m_inf_g": M_INF_G}, ("m_inf_g",))
    with pytest.raises(ValueError, match="pilot"):
        propose_fills([], reference=ref, rivals=[], candidates=[(1.0, 0.0)], time_per_fill_s=1.0, **COLUMN)
    with pytest.raises(ValueError, match="time_per_fill_s"):
        propose_fills(janssen_points(), reference=ref, rivals=[], candidates=[(1.0, 0.0)], time_per_fill_s=0.0,
                      **COLUMN)


def test_an_ellipse_that_collapses_numerically_counts_as_a_full_gain() -> None:
    # an absurd overload (GET /plan?overloads_g=265636040) adds so much information that det(after)
    # cancels to exactly 0 in floating point: the area ratio is ~0, never a division by zero
    from models.design import _area_ratio

    singular = np.array([[4.0, 2.0], [2.0, 1.0]])  # det = 4 - 4 = 0 exactly
    assert _area_ratio(np.eye(2), singular) == 0.0
    assert _area_ratio(np.eye(2), 4.0 * np.eye(2)) == pytest.approx(0.25)  # sqrt(1 / 16)
    # and the planner ranks such a candidate instead of failing (it used to answer 'math domain error')
    eta1, eta2 = models.osl_parameters_at(1.56)
    ref = ModelFit("osl", {"eta1": eta1, "eta2": eta2}, ("eta1", "eta2"))
    masses = [10.0, 40.0, 80.0]
    values = models.predict("osl", ref.params, mass_total_g=masses, **COLUMN).mass_apparent_g
    points = [DesignPoint(m, 0.0, float(v), 5, 0.3) for m, v in zip(masses, values)]
    plan = propose_fills(points, reference=ref, rivals=[], candidates=[(20.0, 265636040.0), (60.0, 0.0)],
                         time_per_fill_s=60.0, count=2, **COLUMN)
    assert {p.overload_g for p in plan.proposals} <= {265636040.0, 0.0} and plan.proposals
