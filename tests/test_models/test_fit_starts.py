"""How many starts an OSL fit runs, and that it still finds the lowest minimum (issue 23).

A fit runs its further starts only where the first start's minimum is shallow (solve.optimise).  The
references are independent of that decision: a grid of chi^2 over (eta1, eta2), each point evaluated by
the public ``predict`` (values with their estimates; the refinement at the fit's resolution) and the minimum refined by
scipy's least_squares from the grid's lowest point, and for the sharp case least_squares from every start
at the fit's resolution, as fits ran before the decision existed.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from models import fit_model, predict
from models.osl import DEFAULT_RESOLUTION, table

RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)
MASSES = np.linspace(5.0, 190.0, 12)


def _campaign(fills: int, seed: int, eta: tuple[float, float] = (0.55, 1.03)) -> tuple[np.ndarray, np.ndarray,
                                                                                   np.ndarray]:
    """Means of ``fills`` fills (OSL truth, Table 1 row 1 by default; Delta = 0.05 g + 4 % of M_e), Delta and
    the sem."""
    truth = np.asarray(predict("osl", {"eta1": eta[0], "eta2": eta[1]}, mass_total_g=MASSES,
                               **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    sem = delta / math.sqrt(fills)
    return truth + np.random.default_rng(seed).standard_normal(MASSES.size) * sem, delta, sem


def _values(theta: np.ndarray) -> np.ndarray:
    """M_e by the public predict at the fit's resolution (predict's own default is twice as fine)."""
    return np.asarray(predict("osl", {"eta1": theta[0], "eta2": theta[1]}, mass_total_g=MASSES,
                              resolution=DEFAULT_RESOLUTION, **RIG).mass_apparent_g)


def _chi2(m_e: np.ndarray, err: np.ndarray, eta1: float, eta2: float, resolution: int = 16) -> float:
    try:
        model = np.asarray(predict("osl", {"eta1": eta1, "eta2": eta2}, mass_total_g=MASSES, resolution=resolution,
                                   **RIG).mass_apparent_g)
    except ValueError:  # outside the admissible domain
        return math.inf
    return float(np.sum(((m_e - model) / err) ** 2))


def _grid_minimum(m_e: np.ndarray, err: np.ndarray) -> tuple[np.ndarray, float]:
    """The lowest chi^2 of a scan of eta2 over the fit's bounds, each eta2 profiled over eta1 on a fine log
    grid (the valleys run along eta1 ~ K_eff (1 - 2/3 mu_w eta2), narrow across) at a coarse resolution, then
    refined at the fit's."""
    best = (math.inf, 0.0, 0.0)
    for e2 in np.linspace(-2.95, 2.35, 16):
        for e1 in np.geomspace(0.2, 3.0, 60):
            best = min(best, (_chi2(m_e, err, e1, e2), e1, e2))
    fun = lambda t: (m_e - _values(t)) / err  # noqa: E731
    sol = least_squares(fun, best[1:], bounds=([1e-3, -3.0], [20.0, 1.0 / math.tan(math.radians(22.0)) - 1e-9]),
                        x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10)
    return sol.x, float(np.sum(sol.fun**2))


@pytest.mark.slow
@pytest.mark.parametrize("tabulated", [False, True])
def test_a_shallow_minimum_runs_every_start_and_finds_the_lower_valley(tabulated, monkeypatch) -> None:
    # single fills, seed 3: the first start (eta2 = 0.5) ends in a valley at eta2 ~ -2.66 (chi^2 34.5); the
    # lower one (chi^2 27.4) is at eta2 ~ 1.05, near the third start.  The march runs every start; on the
    # precomputed table the further start is the one node of the table's chi^2 map below the first
    # minimum, in the lower valley: two starts
    m_e, delta, sem = _campaign(1, 3)
    if not tabulated:
        monkeypatch.setattr(table, "ENABLED", False)
    fit = fit_model("osl", MASSES, m_e, delta, sigma_g=sem, **RIG)
    assert fit.derived["osl_table_fit"] == float(tabulated)
    where, chi2_min = _grid_minimum(m_e, sem)
    assert fit.n_starts == (2 if tabulated else 3)
    # at a fixed resolution chi^2 is rough on a fine scale (the lattice's row count and surface nodes change
    # with eta), and the optimisers stop in different dimples of one valley: the same minimum within 0.01 of
    # chi^2 and 5 % of a standard error (least_squares from the fit's own point moved by that much)
    assert fit.chi2 == pytest.approx(chi2_min, abs=0.01)
    for name, value in zip(("eta1", "eta2"), where):
        assert fit.params[name] == pytest.approx(value, abs=0.05 * fit.stderr[name])
    assert chi2_min < 30.0  # the grid found the lower valley: the comparison says something


@pytest.mark.slow
@pytest.mark.parametrize(("eta", "seed"), [((0.55, 1.03), 3), ((0.71, 0.85), 11), ((0.87, 0.49), 11)])
def test_a_sharp_minimum_runs_one_start_and_finds_the_minimum_every_start_finds(eta, seed) -> None:
    # means of 30 fills: the other starts lie 13-50 linearised errors away; every start ends in one valley
    # (rows 3 and 4, seed 11: a polish that took most of its derivatives from the coarse resolution stopped
    # 0.15-0.2 standard errors short of this minimum, 0.015 above it in chi^2)
    m_e, delta, sem = _campaign(30, seed, eta)
    fit = fit_model("osl", MASSES, m_e, delta, sigma_g=sem, **RIG)
    assert fit.n_starts == 1
    fun = lambda t: (m_e - _values(t)) / sem  # noqa: E731
    ends = [least_squares(fun, x0, bounds=([1e-3, -3.0], [20.0, 2.4]), x_scale="jac", xtol=1e-10, ftol=1e-10,
                          gtol=1e-10) for x0 in ([0.65, 0.5], [0.65, 0.0], [0.46, 1.08])]
    chi2_each = [float(np.sum(e.fun**2)) for e in ends]
    assert max(chi2_each) - min(chi2_each) < 1e-3  # one valley from every start: the reference
    assert fit.chi2 == pytest.approx(min(chi2_each), abs=0.01)  # dimples of one valley (see above)
    for e in ends:
        for name, value in zip(("eta1", "eta2"), e.x):
            assert fit.params[name] == pytest.approx(value, abs=0.05 * fit.stderr[name])
