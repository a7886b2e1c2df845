"""The fits' own minimiser on the OSL table (models.fitting.fast.minimise) against scipy's least_squares.

least_squares (trust-region reflective, on the same residuals and Jacobian) is the independent second
method: from the same start, in the same valley, both must stop at the same minimum, well within a
standard error; where the table does not answer on the way, the minimiser must say so (None) rather
than return a point it could not evaluate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from models.fitting import fast, fit_model, solve
from models.fitting.options import FitOptions
from models.osl import table, tabulated
from models.prediction import predict
from models.registry import Column, get_model


@pytest.fixture(autouse=True)
def _the_table_answers_the_residuals(monkeypatch):
    """least_squares here runs on the model's evaluations, which the table must answer as it answers the
    minimiser (by default the compiled march answers them once loaded: ``tabulated.CURVES``)."""
    monkeypatch.setattr(tabulated, "CURVES", "always")


RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)


def _problem(e1: float, e2: float, fills: int, seed: int = 3, phi_w_deg: float = 22.0, errors: bool = True):
    m_t = np.linspace(5.0, 190.0, 12)
    truth = np.asarray(predict("osl", {"eta1": e1, "eta2": e2}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    m_e = truth + np.random.default_rng(seed).normal(0.0, 1.0, 12) * delta / math.sqrt(fills)
    sigma = delta / math.sqrt(fills) if fills > 1 else None
    column = Column(1.51, 3.8, phi_w_deg, 3)
    problem, _, _ = solve.prepare(get_model("osl"), column, m_t, m_e, delta, 0.0, sigma, FitOptions())
    lo, hi = solve.bounds_of(problem.spec, column, problem.free, {})
    if not errors:
        return problem, lo, hi, None
    stderr = fit_model("osl", m_t, m_e, delta, sigma_g=sigma, **RIG).stderr
    return problem, lo, hi, np.array([stderr["eta1"], stderr["eta2"]])


@pytest.mark.parametrize(("e1", "e2", "fills"), [(0.55, 1.03, 1), (0.55, 1.03, 30), (0.87, 0.49, 30)])
def test_the_minimiser_stops_where_least_squares_does(e1, e2, fills):
    problem, lo, hi, stderr = _problem(e1, e2, fills)
    assert fast.applies(problem)
    fun, _ = fast.objective(problem)
    x0 = np.array([e1 * 0.9, e2 * 1.1])  # in the truth's valley: both methods go to the same minimum
    ours = fast.minimise(problem, x0, lo, hi, 1e-8)
    # the reference differences the residuals itself, so that a wrong exact Jacobian cannot mislead both
    ref = least_squares(fun, x0, jac="3-point", bounds=(lo, hi), x_scale="jac", method="trf", xtol=1e-12,
                        ftol=1e-12, gtol=1e-12)
    assert ours is not None and ours.success and ref.success
    assert np.all(np.abs(ours.x - ref.x) < 1e-3 * stderr), (ours.x, ref.x, stderr)
    assert ours.cost == pytest.approx(ref.cost, rel=1e-8, abs=0.0)  # the tolerance: 1e-8 of the cost
    np.testing.assert_allclose(ours.fun, problem.residuals(ours.x), rtol=1e-7, atol=1e-9)


def test_at_a_bound_the_minimiser_stops_on_it_as_least_squares_does():
    problem, lo, hi, stderr = _problem(0.55, 1.03, 30)
    hi = hi.copy()
    hi[1] = 0.8  # below the minimum's eta2 (about 1): the constrained minimum sits on this bound
    fun, jac = fast.objective(problem)
    x0 = np.array([0.5, 0.6])
    ours = fast.minimise(problem, x0, lo, hi, 1e-8)
    ref = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12,
                        gtol=1e-12)
    assert ours is not None and ours.success
    assert ours.x[1] == 0.8 and ref.x[1] == pytest.approx(0.8, abs=1e-9)
    assert abs(ours.x[0] - ref.x[0]) < 1e-3 * stderr[0]
    assert ours.cost == pytest.approx(ref.cost, rel=1e-8, abs=0.0)  # the tolerance: 1e-8 of the cost


def test_where_the_table_does_not_answer_the_minimiser_says_so():
    problem, lo, hi, _ = _problem(0.55, 1.03, 1, errors=False)
    assert fast.minimise(problem, np.array([5.0, 1.0]), lo, hi, 1e-8) is None  # eta1 = 5: in no patch


def test_a_fit_whose_table_does_not_serve_it_never_uses_the_minimiser():
    problem, _, _, _ = _problem(0.55, 1.03, 1, phi_w_deg=25.0, errors=False)
    assert not fast.applies(problem)


def test_the_chi2_map_is_the_marchs_chi2_at_its_points(monkeypatch):
    # the map (a Hermite interpolation on the table's traces at the grid) against the march's own values
    problem, _, _, _ = _problem(0.55, 1.03, 1, errors=False)
    chi2, eta1, eta2 = fast.grid_chi2(problem)
    finite = np.flatnonzero(np.isfinite(chi2))
    assert finite.size > 0.8 * chi2.size
    monkeypatch.setattr(table, "ENABLED", False)
    for i in finite[:: max(1, finite.size // 12)]:
        march = problem.chi2(np.array([eta1[i], eta2[i]]))
        assert chi2[i] == pytest.approx(march, rel=2e-3, abs=0.05), (eta1[i], eta2[i])


def test_where_the_map_resolves_the_valleys_it_replaces_the_further_starts(monkeypatch):
    # single fills of Table 1 row 1: the problem's first start ends in a higher valley (eta2 ~ -2.66, chi^2
    # 34.5); the march then runs its two other starts, the table the map's one node below that minimum, in
    # the lower valley (chi^2 27.4): the same minimum
    m_t = np.linspace(5.0, 190.0, 12)
    truth = np.asarray(predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    m_e = truth + np.random.default_rng(3).normal(0.0, 1.0, 12) * delta
    ours = fit_model("osl", m_t, m_e, delta, **RIG)
    monkeypatch.setattr(table, "ENABLED", False)
    march = fit_model("osl", m_t, m_e, delta, **RIG)
    assert ours.n_starts == 2 and march.n_starts == 3
    for name in ("eta1", "eta2"):
        assert abs(ours.params[name] - march.params[name]) < 0.01 * march.stderr[name]


def test_profile_limits_on_the_table_are_where_the_marchs_profile_rises_by_the_threshold(monkeypatch):
    # the profile runs the table's minimiser with one parameter held; the reference re-minimises the other
    # parameter by least_squares on the march (the table off) at each reported limit, and takes the march's
    # own minimum: chi^2 must have risen there by the 68 % threshold (chi2(1)'s 0.989, known errors, times the
    # Birge ratio squared where the model does not follow the points, p < 0.01: here it does not, chi^2 27.4
    # for 10 dof)
    from scipy.stats import chi2 as chi2_dist

    problem, lo, hi, _ = _problem(0.55, 1.03, 30, errors=False)
    fit = fit_model("osl", problem.m_t, problem.m_e, problem.delta, sigma_g=problem.sigma, profile_levels=(0.68,),
                    **RIG)
    assert fit.interval_kind == "profile" and fit.derived["osl_table_fit"] == 1.0
    monkeypatch.setattr(table, "ENABLED", False)
    best = least_squares(problem.residuals, np.array([fit.params["eta1"], fit.params["eta2"]]), bounds=(lo, hi),
                         x_scale="jac", method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    chi2_min = problem.chi2(best.x)
    dof = problem.m_t.size - 2
    q = chi2_dist.ppf(0.68, 1) * (chi2_min / dof if chi2_dist.sf(chi2_min, dof) < 0.01 else 1.0)
    for i, name in enumerate(problem.free):
        j = 1 - i
        for v in fit.profile[name]["68"]:
            def held(t, v=v, i=i, j=j):
                theta = np.empty(2)
                theta[i], theta[j] = v, t[0]
                return problem.residuals(theta)

            other = least_squares(held, best.x[j:j + 1], bounds=(lo[j:j + 1], hi[j:j + 1]), x_scale="jac",
                                  method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12)
            rise = 2.0 * other.cost * problem.m_t.size - chi2_min
            assert rise == pytest.approx(q, abs=2e-3), (name, v, rise, q)


def test_the_linearisation_check_on_the_table_is_the_marchs(monkeypatch):
    # the check's nine chi^2 come from the table where it serves the fit; the march's chi^2 at the same
    # points (the table off) give the same ratios to the table's accuracy
    from models.fitting import intervals

    problem, lo, hi, _ = _problem(0.55, 1.03, 1, errors=False)
    fit = fit_model("osl", problem.m_t, problem.m_e, problem.delta, **RIG)
    theta, cov = np.array([fit.params["eta1"], fit.params["eta2"]]), np.array(fit.covariance)
    ours, _ = intervals.linearity(problem, theta, cov, lo, hi, restart=False)
    assert ours == fit.linearity
    monkeypatch.setattr(table, "ENABLED", False)
    march, _ = intervals.linearity(problem, theta, cov, lo, hi, restart=False)
    for name, levels in march.items():
        for level, pair in levels.items():
            assert ours[name][level] == pytest.approx(pair, rel=1e-4), (name, level)


def test_a_fit_outside_the_tables_patches_runs_the_coarse_phase(monkeypatch):
    # phi_w 22 deg (the table's column), but eta1 = 3 lies in no patch: the fit marches, so it runs its coarse
    # phase (resolution 16) before the polish, and finds the minimum least_squares finds on the march
    m_t = np.linspace(5.0, 120.0, 10)
    truth = np.asarray(predict("osl", {"eta1": 3.0, "eta2": 0.4}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.02 + 0.01 * truth
    m_e = truth + np.random.default_rng(5).normal(0.0, 1.0, m_t.size) * delta / math.sqrt(30)
    column = Column(1.51, 3.8, 22.0, 3)
    problem, _, _ = solve.prepare(get_model("osl"), column, m_t, m_e, delta, 0.0, delta / math.sqrt(30),
                                  FitOptions())
    lo, hi = solve.bounds_of(problem.spec, column, problem.free, {})
    start = solve.starts_of(problem, {}, lo, hi)[0]
    assert fast.serves(problem) and not fast.covers(problem, start)
    coarse = solve._coarse(problem, start)
    assert coarse is not None and coarse.options.resolution == solve.COARSE_RESOLUTION
    fit = fit_model("osl", m_t, m_e, delta, sigma_g=delta / math.sqrt(30), **RIG)
    assert fit.success and fit.derived["osl_table_fit"] == 0.0
    monkeypatch.setattr(table, "ENABLED", False)
    ref = least_squares(problem.residuals, np.array([3.0, 0.4]), bounds=(lo, hi), x_scale="jac", method="trf",
                        xtol=1e-12, ftol=1e-12, gtol=1e-12)
    for i, name in enumerate(problem.free):
        assert abs(fit.params[name] - ref.x[i]) < 0.01 * fit.stderr[name], (name, fit.params[name], ref.x[i])


@pytest.mark.slow
def test_a_fresh_process_fits_on_the_table_without_scipy_or_numba() -> None:
    # a lab script's first fit: the table's minimiser, covariance and check need neither scipy.optimize (some
    # 0.45 s to import) nor the compiled march; the same parameters as this process's fit of the same points
    import json
    import subprocess
    import sys

    m_t = np.linspace(5.0, 190.0, 12)
    truth = np.asarray(predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    m_e = truth + np.random.default_rng(3).normal(0.0, 1.0, 12) * delta
    code = ("import json, sys\nimport models\n"
            f"fit = models.fit_model('osl', {m_t.tolist()}, {m_e.tolist()}, {delta.tolist()}, **{RIG!r})\n"
            "print(json.dumps([fit.params, fit.derived.get('osl_table_fit'), sorted(sys.modules)]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    params, on_table, loaded = json.loads(out.splitlines()[-1])
    assert on_table == 1.0
    assert not {m for m in loaded if m.split(".")[0] in ("scipy", "numba")}, sorted(loaded)
    here = fit_model("osl", m_t, m_e, delta, **RIG).params
    assert params == pytest.approx(here, rel=1e-9)
