"""The dispersion model Delta(M_e, rho): recovery of a known law, its limits, and who uses it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models.dispersion import SPARSE_N, fit_dispersion, point_errors


def _groups(seed: int, *, a_g: float = 0.8, p: float = 1.6, c: float = 6.0, n: int = 6, m_ref: float = 30.0):
    """Groups of n normal fills whose true spread is a (M_e/m_ref)^p exp(c (rho - 1.55)); the same
    fills are seen at three densities (as in a campaign, where each fill steps through them all)."""
    rng = np.random.default_rng(seed)
    m_e = np.tile(np.linspace(5.0, 60.0, 12), 3)
    rho = np.repeat([1.53, 1.55, 1.57], 12)
    true = a_g * (m_e / m_ref) ** p * np.exp(c * (rho - 1.55))
    samples = np.tile(rng.normal(0.0, 1.0, (12, n)), (3, 1)) * true[:, None]
    return m_e, samples.std(axis=1, ddof=1), np.full(m_e.size, n), rho, true


def test_a_known_law_is_recovered_within_its_errors() -> None:
    pulls = []
    for seed in range(20):
        m_e, s, n, rho, true = _groups(seed)
        model = fit_dispersion(m_e, s, n, rho, reference_density_g_cm3=1.55)
        assert model.available, model.message
        # compare the fitted and true Delta at the reference mass and density: log A -> log of the truth there
        a_true = 0.8 * (model.reference_mass_g / 30.0) ** 1.6
        cov = np.array(model.covariance)
        pulls.append([(math.log(model.amplitude_g) - math.log(a_true)) / math.sqrt(cov[0, 0]),
                      (model.exponent - 1.6) / math.sqrt(cov[1, 1]),
                      (model.density_slope_cm3_g - 6.0) / math.sqrt(cov[2, 2])])
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls) < 4.0)
    assert np.all(np.abs(pulls.mean(axis=0)) < 0.8)  # unbiased to within the spread of 20 means
    # errors of the right size for A and p (the fills count once); c is pinned by the shared fills
    assert np.all((pulls[:, :2].std(axis=0) > 0.6) & (pulls[:, :2].std(axis=0) < 1.5))


def test_one_density_holds_the_density_slope_at_zero() -> None:
    m_e, s, n, rho, _ = _groups(1)
    at = rho == 1.55
    model = fit_dispersion(m_e[at], s[at], n[at], rho[at], reference_density_g_cm3=1.55)
    assert model.available and model.density_slope_cm3_g == 0.0 and model.n_densities == 1


def test_too_few_groups_say_so() -> None:
    model = fit_dispersion([10.0, 20.0, 30.0], [0.1, 0.0, 0.3], [3, 1, 1], [1.55] * 3, reference_density_g_cm3=1.55)
    assert not model.available and "1 group(s) with two or more fills" in model.message
    with pytest.raises(ValueError, match="no dispersion model"):
        model.delta_g([10.0])


def test_sparse_points_take_the_model_and_dense_ones_keep_their_spread() -> None:
    m_e, s, n, rho, _ = _groups(2)
    model = fit_dispersion(m_e, s, n, rho, reference_density_g_cm3=1.55)
    rel = float(model.relative_error([40.0])[0])
    assert 0.005 < rel < 0.2  # 12 groups of 6 fills pin Delta to some per cent
    n_model_wins = SPARSE_N + 1
    n_own_wins = int(1 + 0.5 / (0.5 * rel) ** 2)  # 1/sqrt(2 (n - 1)) = rel / 2
    used, from_model = point_errors([20.0, 40.0, 40.0, 40.0], [0.0, 0.5, 0.5, 0.5],
                                    [1, SPARSE_N - 1, n_model_wins if rel < 1 / math.sqrt(2 * SPARSE_N) else 2,
                                     n_own_wins], model)
    assert list(from_model) == [True, True, True, False]
    assert used[0] == pytest.approx(float(model.delta_g([20.0])[0]))
    assert used[3] == 0.5
    # an n = 1 point's Delta follows the law, not a floor: between the neighbouring groups' spreads
    assert 0.8 * (20.0 / 30.0) ** 1.6 * 0.6 < used[0] < 0.8 * (20.0 / 30.0) ** 1.6 * 1.6


@pytest.mark.slow  # hundreds of refits
def test_the_models_relative_error_is_the_spread_of_refits() -> None:
    # second method: refit on independent campaigns and compare the scatter of log Delta(40 g)
    logs, rels = [], []
    for seed in range(40):
        m_e, s, n, rho, _ = _groups(100 + seed)
        model = fit_dispersion(m_e, s, n, rho, reference_density_g_cm3=1.55)
        logs.append(math.log(float(model.delta_g([40.0])[0])))
        rels.append(float(model.relative_error([40.0])[0]))
    assert float(np.std(logs, ddof=1)) == pytest.approx(float(np.median(rels)), rel=0.35)


def test_the_model_says_where_it_extrapolates() -> None:
    m_e, s, n, rho, _ = _groups(3)  # groups at M_e 5-60 g
    model = fit_dispersion(m_e, s, n, rho, reference_density_g_cm3=1.55)
    assert model.calibrated_mass_g == (5.0, 60.0)
    assert model.extrapolated([3.0, 5.0, 30.0, 60.0, 61.0]).tolist() == [True, False, False, False, True]
    assert model.to_dict()["calibrated_mass_range_g"] == [5.0, 60.0]
    none = fit_dispersion(m_e[:2], s[:2], n[:2], rho[:2], reference_density_g_cm3=1.55)
    assert not none.available and not none.extrapolated([3.0]).any()  # no model: nothing is extrapolated
