"""Do the fits' intervals cover?  Coverage of the linearised, profile-likelihood and default intervals.

Run:  python -m benchmarks.bench_coverage [--seeds 300] [--fills 1 30] [--models janssen osl elastic osl2d]
      [--first-seed 0] [--only 'row 4'] [--calibrate B] [--fast] [--dump FILE]
      python -m benchmarks.bench_coverage --pool FILE [FILE ...] [--split eta2 0 0.99]

For each truth and each number of fills per point, ``--seeds`` campaigns are simulated and fitted
with the truth's own model.  A point is the mean of n fills at one poured mass (10 masses, 10-120 g).
Truths:

* Janssen and OSL (3D) at the ends of the paper's Table 1, and the elastic column (nu = 0.35, its
  shipped table), evaluated by our own code; each fill
  deviates from the truth by the simulator's packing noise, sd = 3 g (M_e / M_inf)^2 (its PackingNoise
  defaults).
* "OSL 2D slab": Table 1 row 1's (eta1, eta2) in a slab of width 3.8 cm (masses per cm of slab),
  with a truth no code of the package made: ``slab_base_load`` below traces the characteristics of
  the 2D system back to the top, the axis and the wall (the exact solution for any eta2; it
  reproduces the published test vector to its 5 digits), and a noise law of its own, sd = 20 mg +
  5 % of M_e.  It is fitted with the package's 2D OSL model.

The points' standard errors are those the service uses: with 30 fills, Delta / sqrt(30) with Delta
from the dispersion model fitted to the campaign's 10 groups (or a point's own spread where that is
more precise, models.dispersion); with one fill, the true noise law taken as the dispersion model (a
campaign with repeated fills elsewhere pins it down; this measures the intervals of the fit, not the
dispersion model).

Three intervals per parameter:

* linearised: value +- z stderr (z = 1, 1.96);
* profile: the profile-likelihood interval.  It contains the truth exactly when chi^2 re-minimised with
  the parameter held at its true value rises by less than the chi^2(1) quantile (1, 3.84; times the
  errors' scale where the model does not fit) above the minimum, so one constrained fit per parameter
  decides it for both levels: z_prof = sign(estimate - truth) sqrt(that rise) is the profile's pivot;
* default: what /fits serves by default (intervals=auto), judged by the pivot: the profile for the closed forms whose
  profiles are always computed (Janssen) and where the fit's linearisation check fails
  (models.fitting.intervals.linearity), else the linearised one.  For OSL where the check fails the default is
  the tested profile (service.analysis.fits.TESTED; with single fills, as /fits tests where most points are
  single fills): its pivot is the likelihood-ratio test of the true value at
  critical values drawn by TEST_REPLICATES replicates at the constrained estimate there
  (models.fitting.intervals.lr_test_threshold), coded 0, 1.5 or 3 like the calibrated one, so the default row's
  sd(z) means nothing for those campaigns.

* calibrated (``--calibrate B``): the profile at the likelihood-ratio thresholds of B parametric-bootstrap
  replicates per fit (models.fitting.intervals.lr_calibration; /fits?intervals=calibrated).  Its pivot is
  coded 0, 1.5 or 3 (inside both, the 95 % only, neither), so only its coverage columns mean something.

Under each row a line splits the default interval's hits by whether the fit warned that neither interval
of the parameter can be vouched for (an estimate at its bound, a profile limit not found), and counts the
silent 95 % misses (no such warning).

``--fast`` skips the served intervals: each campaign is fitted without them, from its starts and four more
along OSL's eta1-eta2 valley (the lowest chi^2 kept, in place of the profiles' restarts), and only the pivots
are taken; the default row's pivot is the same, its "served interval" line is then meaningless.

A line per row also counts the served intervals themselves (the fit's own profile limits, found by its
root search, or value -+ z stderr): where they and the default row differ, the root search missed.

Every campaign is fitted as /fits fits it by default, with its profiles where they are served; so the
optimum of every row is the served one, including where a profile found a lower chi^2 and the fit
restarted from there (models.fitting.intervals.LowerMinimum).

``--dump FILE`` appends one JSON line per campaign and parameter (seed, estimate, stderr, both pivots, which
interval the default serves, whether the fit warned); ``--pool FILE ...`` runs nothing and pools such files
(pieces with disjoint seed ranges, a seed seen twice counted once): the default interval's coverage over all
their campaigns with its binomial sd, the 68.3 % and 95 % quantiles of 2 ln LR at the truth (z_prof^2;
chi^2(1) has 1 and 3.84), and the split by the 'neither interval' warning.

Coverage: the share of campaigns whose interval contains the true parameter, for the 68.3 % and 95 %
intervals; +- is the binomial standard deviation of that share.  Targets: 68 +- 3 % and 95 +- 2 %.
sd(z) is the standard deviation of the pivot (estimate - truth) / stderr, or z_prof: 1 if the
interval's width is right.  Each seed's campaign depends on the seed alone, so disjoint seed ranges
(``--first-seed``) add up: the hit counts are printed under the table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.stats import chi2 as chi2_dist

from models.dispersion import fit_dispersion, point_errors
from models.fitting import MISFIT_P, TEST_REPLICATES, FitOptions, FitResult, fit_model
from models.fitting.intervals import data_seed, lr_test_threshold
from models.fitting.solve import bounds_of, prepare
from models.prediction import predict
from models.registry import Column, get_model
from service.analysis.fits import PROFILE_LEVELS, PROFILED, TESTED

MASSES_G = np.linspace(10.0, 120.0, 10)
DIAMETER_CM, PHI_W_DEG = 3.8, 22.0
LEVELS = (0.6827, 0.95)
Z = {0.6827: 1.0, 0.95: 1.959964}


def slab_base_load(height_cm: float, eta1: float, eta2: float, mu_w: float, radius_cm: float,
                   density_g_cm3: float, overload_g_cm2: float = 0.0, nx: int = 4001) -> float:
    """Base load of the 2D OSL slab (g per cm of slab), by tracing characteristics (independent code).

    Riemann variables w+- = eta1 P + c+- S travel along dx/dz = c+- (c+ > 0 > c-), each gaining
    eta1 rho g per unit depth; at the top w+- = eta1 q; the axis (x = 0, S = 0) returns w+ = w-; the wall
    (x = R, friction fully mobilised) returns w- = rho_w w+ with rho_w = (1 - mu_w c+) / (1 + mu_w |c-|).
    Each value is traced back to where it came from, recursively; F = 2 int_0^R P(x, H) dx (trapezoid,
    exact up to ~1e-7 at the kinks).  Checked against the published vector for (0.55, 1.03, tan 22 deg,
    R = 1.9 cm, rho 1.51): F(H = R, 2R, 3R, 5R, 8R) = 9.8550, 17.6156, 23.2818, 30.2777, 35.3929 g/cm."""
    root = math.sqrt(eta2 * eta2 + 4.0 * eta1)
    cp, cm = 0.5 * (eta2 + root), 0.5 * (root - eta2)  # c+ and |c-|
    rho_w = (1.0 - mu_w * cp) / (1.0 + mu_w * cm)
    gain, top, r = eta1 * density_g_cm3, eta1 * overload_g_cm2, radius_cm

    def w_plus(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = np.empty(x.shape)
        head = x - cp * z >= 0.0  # the characteristic starts at the top
        out[head] = top + gain * z[head]
        back = ~head
        if back.any():  # from the axis at depth z - x / c+
            out[back] = w_minus(np.zeros(int(back.sum())), z[back] - x[back] / cp) + gain * x[back] / cp
        return out

    def w_minus(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        out = np.empty(x.shape)
        head = x + cm * z <= r
        out[head] = top + gain * z[head]
        back = ~head
        if back.any():  # from the wall at depth z - (R - x) / |c-|
            lag = (r - x[back]) / cm
            out[back] = rho_w * w_plus(np.full(int(back.sum()), r), z[back] - lag) + gain * lag
        return out

    x = np.linspace(0.0, r, nx)
    z = np.full(nx, float(height_cm))
    p = (cp * w_minus(x, z) + cm * w_plus(x, z)) / ((cp + cm) * eta1)
    return float(2.0 * np.trapezoid(p, x))


@dataclass(frozen=True)
class Truth:
    """One row's truth: the model fitted, its true parameters, the column, the curve and the noise law."""

    label: str
    key: str  # the --models name
    model: str
    params: dict
    density_g_cm3: float
    dimension: int
    curve: Callable[[], np.ndarray]  # true M_e at MASSES_G
    noise_sd_g: Callable[[np.ndarray], np.ndarray]  # sd of one fill at the true M_e


def _ours(model: str, params: dict, rho: float) -> Callable[[], np.ndarray]:
    return lambda: predict(model, params, mass_total_g=MASSES_G, tolerance=1e-3, density_g_cm3=rho,
                           diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG).mass_apparent_g


def _packing(model: str, params: dict, rho: float) -> Callable[[np.ndarray], np.ndarray]:
    m_inf = predict(model, params, mass_total_g=MASSES_G[:1], density_g_cm3=rho, diameter_cm=DIAMETER_CM,
                    phi_w_deg=PHI_W_DEG).m_inf_g
    return lambda m_e: 3.0 * (m_e / m_inf) ** 2 + 1e-3


def _slab() -> np.ndarray:
    mu_w = math.tan(math.radians(PHI_W_DEG))
    return np.array([slab_base_load(m / (1.51 * DIAMETER_CM), 0.55, 1.03, mu_w, DIAMETER_CM / 2.0, 1.51)
                     for m in MASSES_G])


def truths() -> list[Truth]:
    """The rows (built lazily: the 3D ones evaluate our solver once)."""
    rows = []
    for label, model, params, rho in [
            ("Janssen, M_inf 61.9 g (rho 1.51)", "janssen", {"m_inf_g": 61.9}, 1.51),
            ("Janssen, M_inf 48.5 g (rho 1.59)", "janssen", {"m_inf_g": 48.5}, 1.59),
            ("OSL row 1 (0.55, 1.03; rho 1.51)", "osl", {"eta1": 0.55, "eta2": 1.03}, 1.51),
            ("OSL row 4 (0.87, 0.49; rho 1.59)", "osl", {"eta1": 0.87, "eta2": 0.49}, 1.59)]:
        rows.append(Truth(label, model, model, params, rho, 3, _ours(model, params, rho),
                          _packing(model, params, rho)))
    rows.append(Truth("elastic, nu 0.35 (rho 1.55)", "elastic", "elastic", {"nu": 0.35}, 1.55, 3,
                      _ours("elastic", {"nu": 0.35}, 1.55), _packing("elastic", {"nu": 0.35}, 1.55)))
    rows.append(Truth("OSL 2D slab, row 1 (0.55, 1.03; independent tracer)", "osl2d", "osl",
                      {"eta1": 0.55, "eta2": 1.03}, 1.51, 2, _slab, lambda m_e: 0.02 + 0.05 * m_e))
    return rows


def campaign(model: str, params: dict, rho: float, fills: int, rng: np.random.Generator):
    """(M_e means, their standard errors, Delta) of one campaign with our solver's truth and the packing noise."""
    truth = Truth("", model, model, params, rho, 3, _ours(model, params, rho), _packing(model, params, rho))
    return draw(truth, truth.curve(), fills, rng)


def draw(truth: Truth, curve: np.ndarray, fills: int, rng: np.random.Generator):
    """(M_e means, their standard errors, Delta) of one simulated campaign."""
    sd = truth.noise_sd_g(curve)
    draws = curve[:, None] + sd[:, None] * rng.standard_normal((MASSES_G.size, fills))
    means = draws.mean(axis=1)
    if fills == 1:
        return means, sd, sd
    # as the service does: the campaign's dispersion model, or a point's own spread where more precise
    spread = draws.std(axis=1, ddof=1)
    rho = truth.density_g_cm3
    model = fit_dispersion(means, spread, [fills] * means.size, [rho] * means.size, reference_density_g_cm3=rho)
    delta, _ = point_errors(means, spread, [fills] * means.size, model)
    return means, delta / math.sqrt(fills), delta


def _error_scale(fit: FitResult) -> float:
    """The errors' scale of a fit with known errors, as the fits take it: the Birge ratio squared where the model
    does not follow its points (chi-square p < MISFIT_P, about 1 % of campaigns), else 1."""
    dof = fit.n - len(fit.free)
    if fit.chi2 is not None and dof > 0 and chi2_dist.sf(fit.chi2, dof) < MISFIT_P:
        return float(fit.chi2) / dof
    return 1.0


def profile_pivot(truth: Truth, fit: FitResult, name: str, m_e, sem, delta) -> tuple[float, dict[str, float]]:
    """sign(estimate - truth) sqrt(rise of the profile chi^2 at the true value, over the errors' scale), and the
    constrained estimate there (every free parameter, ``name`` at its true value)."""
    kw = dict(density_g_cm3=truth.density_g_cm3, diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG,
              dimension=truth.dimension, sigma_g=sem)
    others = [k for k in fit.free if k != name]
    if others:
        held = fit_model(truth.model, MASSES_G, m_e, delta, fixed={name: truth.params[name]}, free=others,
                         start={k: fit.params[k] for k in others}, jacobian="optimiser", **kw)
        chi2_held = held.chi2
    else:
        held = fit_model(truth.model, MASSES_G, m_e, delta, fixed={name: truth.params[name]}, free=[], **kw)
        chi2_held = held.chi2
    chi2_min = float(fit.chi2 if fit.chi2 is not None else math.nan)  # fitted with sigma_g: chi2 is known
    scale = _error_scale(fit)
    rise = max(float(chi2_held if chi2_held is not None else math.nan) - chi2_min, 0.0) / scale
    held_at = {k: float(held.params[k]) for k in fit.free}
    return math.copysign(math.sqrt(rise), fit.params[name] - truth.params[name]), held_at


def tested_pivot(truth: Truth, fit: FitResult, name: str, z_prof: float, held_at: dict[str, float], m_e, sem,
                 delta) -> tuple[float, dict[str, float]]:
    """The tested interval's pivot: its likelihood-ratio test of the true value, with the critical values drawn
    at the constrained estimate there (models.fitting.intervals.lr_test_threshold, with the replicates the served
    fit draws: the same seed from the same data).  Coded like the calibrated one, 0, 1.5 or 3 (inside both
    levels, the 95 % only, neither) with the sign of z_prof; and the thresholds."""
    column = Column(truth.density_g_cm3, DIAMETER_CM, PHI_W_DEG, truth.dimension)
    problem, _, _ = prepare(get_model(truth.model), column, MASSES_G, m_e, delta, 0.0, sem, FitOptions())
    lo, hi = bounds_of(problem.spec, column, problem.free, {})
    normals = np.random.default_rng(data_seed(problem, None)).standard_normal((TEST_REPLICATES, MASSES_G.size))
    theta0 = np.array([held_at[k] for k in problem.free])
    q, _ = lr_test_threshold(problem, theta0, problem.free.index(name), lo, hi, LEVELS, normals, 1e-8,
                             _error_scale(fit))
    q68, q95 = q.get("68.3", 1.0), q.get("95", Z[0.95] ** 2)
    w = z_prof * z_prof
    return math.copysign(0.0 if w <= q68 else (1.5 if w <= q95 else 3.0), z_prof), {"68.3": q68, "95": q95}


VALLEY_ETA2 = (-2.5, -1.0, 1.5, 2.2)  # --fast: more starts along the fit's own eta1-eta2 valley


def valley_fit(truth: Truth, m_e, sem, delta) -> FitResult:
    """--fast: the fit without its served intervals, from its own starts and VALLEY_ETA2 (eta1 keeping the first
    fit's deep asymptote, k_eff = eta1 / (1 - c mu_w eta2)), the lowest chi^2 kept: it stands in for the restarts
    that the served profiles make (models.fitting.intervals.LowerMinimum), at a fifth of their cost."""
    kw = dict(sigma_g=sem, density_g_cm3=truth.density_g_cm3, diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG,
              dimension=truth.dimension)
    fit = fit_model(truth.model, MASSES_G, m_e, delta, **kw)
    if truth.model != "osl" or not fit.success:
        return fit
    c = (2.0 / 3.0 if truth.dimension == 3 else 0.5) * math.tan(math.radians(PHI_W_DEG))
    k_eff = fit.params["eta1"] / (1.0 - c * fit.params["eta2"])
    for eta2 in VALLEY_ETA2:
        other = fit_model("osl", MASSES_G, m_e, delta, start={"eta1": k_eff * (1.0 - c * eta2), "eta2": eta2}, **kw)
        if other.success and other.chi2 is not None and fit.chi2 is not None and other.chi2 < fit.chi2 - 1e-6:
            fit = other
    return fit


def run(seeds: int, fills_list: list[int], models: tuple[str, ...] = ("janssen", "osl", "elastic", "osl2d"),
        first_seed: int = 0, only: str = "", calibrate: int = 0, fast: bool = False,
        dump: str = "") -> list[dict]:
    rows = []
    records: list[dict] = []  # one per campaign and parameter, for --dump
    kinds = ("linearised", "profile", "default") + (("calibrated",) if calibrate else ())
    for truth in (t for t in truths() if t.key in models and only in t.label):
        curve = truth.curve()
        for fills in fills_list:
            t0 = time.perf_counter()
            z: dict[tuple[str, str], list[float]] = {(kind, name): [] for kind in kinds for name in truth.params}
            flagged = 0
            served: dict[str, list[int]] = {name: [0, 0, 0] for name in truth.params}  # hits at 68, 95; campaigns
            # the default interval's hits at 68, 95 and campaigns, split by whether the fit warns that neither
            # interval of the parameter can be vouched for (its estimate at a bound, or a profile limit not found)
            warned: dict[str, list[int]] = {name: [0, 0, 0] for name in truth.params}
            vouched: dict[str, list[int]] = {name: [0, 0, 0] for name in truth.params}
            for seed in range(first_seed, first_seed + seeds):
                rng = np.random.default_rng(1000 * fills + seed)
                m_e, sem, delta = draw(truth, curve, fills, rng)
                # fitted as /fits does by default (intervals=auto): profiles for the closed forms and where the
                # linearisation check fails; a profile that finds a lower chi^2 restarts the fit from there
                if fast:
                    fit = valley_fit(truth, m_e, sem, delta)
                else:
                    fit = fit_model(truth.model, MASSES_G, m_e, delta, sigma_g=sem,
                                    density_g_cm3=truth.density_g_cm3, diameter_cm=DIAMETER_CM, phi_w_deg=PHI_W_DEG,
                                    dimension=truth.dimension,
                                    profile_levels=PROFILE_LEVELS if truth.model in PROFILED or calibrate else (),
                                    auto_profile_levels=PROFILE_LEVELS, calibration=calibrate,
                                    lr_test_replicates=TEST_REPLICATES if truth.model in TESTED and fills == 1
                                    else 0)
                if not fit.success or fit.chi2 is None:
                    continue
                flagged += fit.linearised_trusted is False
                for name, true in truth.params.items():
                    se = fit.stderr.get(name)
                    if se is None:
                        continue
                    z_lin = (fit.params[name] - true) / se
                    z_prof, held_at = profile_pivot(truth, fit, name, m_e, sem, delta)
                    z[("linearised", name)].append(z_lin)
                    z[("profile", name)].append(z_prof)
                    served_profile = truth.model in PROFILED or fit.linearised_trusted is False
                    # the served interval itself (the fit's own profile limits, or value -+ z stderr): what
                    # /fits returns, as a check on the pivot's ideal profile
                    limits = {}
                    for k, level in enumerate(("68.3", "95")):
                        low, high = fit.interval(name, level) or (math.nan, math.nan)
                        served[name][k] += int(low <= true <= high)
                        limits[level] = [low, high]
                    served[name][2] += 1
                    z_default = z_prof if served_profile else z_lin
                    default = "profile" if served_profile else "linearised"
                    tested: dict[str, float] | None = None
                    if truth.model in TESTED and fills == 1 and fit.linearised_trusted is False and not calibrate:
                        # what /fits serves there: the profile at thresholds tested at each end; its pivot is the
                        # test of the true value, with its critical values drawn there
                        z_default, tested = tested_pivot(truth, fit, name, z_prof, held_at, m_e, sem, delta)
                        default = "tested"
                    z[("default", name)].append(z_default)
                    neither = any(w.startswith(f"neither interval of {name} ") for w in fit.warnings)
                    split = warned if neither else vouched
                    split[name][0] += int(abs(z_default) <= Z[0.6827])
                    split[name][1] += int(abs(z_default) <= Z[0.95])
                    split[name][2] += 1
                    records.append({"truth": truth.label, "fills": fills, "seed": seed, "param": name,
                                    "true": true, "estimate": fit.params[name], "stderr": se, "z_lin": z_lin,
                                    "z_prof": z_prof, "default": default, "z_default": z_default,
                                    "lr_test_thresholds": tested,
                                    "neither": neither, "chi2": fit.chi2,
                                    "params": {k: fit.params[k] for k in fit.free}, "served": limits,
                                    "warnings": list(fit.warnings)})
                    if calibrate:  # z_prof^2 is 2 ln LR over the errors' scale, the unit of the calibrated thresholds
                        q = (fit.lr_calibration or {}).get("thresholds", {}).get(name, {})
                        q68, q95 = q.get("68.3", 1.0), q.get("95", Z[0.95] ** 2)
                        # a pivot that the two thresholds map onto the normal's: |z| <= 1 iff z_prof^2 <= q68, etc.
                        w = z_prof * z_prof
                        z_cal = 0.0 if w <= q68 else (1.5 if w <= q95 else 3.0)
                        z[("calibrated", name)].append(math.copysign(z_cal, z_prof))
                if (seed - first_seed + 1) % 10 == 0:  # progress, so a long run can be timed early
                    print(f"#   seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
            for kind in kinds:
                for name in truth.params:
                    zs = np.abs(np.array(z[(kind, name)]))
                    if zs.size:
                        k68, k95 = (int(np.sum(zs <= Z[lv])) for lv in LEVELS)
                        rows.append({"truth": truth.label, "fills": fills, "interval": kind, "param": name,
                                     "n": int(zs.size), "k68": k68, "k95": k95, "c68": k68 / zs.size,
                                     "c95": k95 / zs.size, "sd_z": float(np.std(z[(kind, name)], ddof=1))
                                     if zs.size > 1 else math.nan,
                                     "sum_z": float(np.sum(z[(kind, name)])), "sum_z2": float(np.sum(zs * zs)),
                                     "flagged": flagged})
            print(f"# {truth.label}, {fills} fill(s): {time.perf_counter() - t0:.0f} s, linearisation check failed "
                  f"on {flagged} campaign(s)", flush=True)
            for name, (h68, h95, n) in served.items():
                print(f"# {truth.label}, {fills} fill(s), served interval {name}: 68 % {h68}/{n}, 95 % {h95}/{n}",
                      flush=True)
                (v68, v95, nv), (w68, w95, nw) = vouched[name], warned[name]
                print(f"# {truth.label}, {fills} fill(s), default {name}: vouched for in {nv}: 68 % {v68}/{nv}, "
                      f"95 % {v95}/{nv}; 'neither interval' warned in {nw}: 68 % {w68}/{nw}, 95 % {w95}/{nw}; "
                      f"silent 95 % misses {nv - v95}", flush=True)
    if dump:
        with open(dump, "a", encoding="utf-8") as out:
            out.writelines(json.dumps(r) + "\n" for r in records)
    return rows


def table(rows: list[dict]) -> str:
    out = ["| truth | fills per point | interval | parameter | seeds | 68 % coverage | 95 % coverage | sd(z) |",
           "|---|---:|---|---|---:|---:|---:|---:|"]
    for r in rows:
        s68 = 100 * math.sqrt(0.6827 * 0.3173 / r["n"])
        s95 = 100 * math.sqrt(0.95 * 0.05 / r["n"])
        out.append(f"| {r['truth']} | {r['fills']} | {r['interval']} | {r['param']} | {r['n']} "
                   f"| {100 * r['c68']:.1f} +- {s68:.1f} % | {100 * r['c95']:.1f} +- {s95:.1f} % | {r['sd_z']:.2f} |")
    # the hit counts and sums of z and z^2, so that runs on disjoint seed ranges (--first-seed) add up exactly
    out += [f"# {r['truth']}, {r['fills']} fill(s), {r['interval']} {r['param']}: "
            f"68 % {r['k68']}/{r['n']}, 95 % {r['k95']}/{r['n']}, sum z^2 {r['sum_z2']:.3f}, sum z {r['sum_z']:.3f}, "
            f"check failed {r['flagged']}" for r in rows]
    return "\n".join(out)


def _seed_ranges(seeds: list[int]) -> str:
    """Sorted seeds as ranges, e.g. "0-1499" or "0-299, 500-599"."""
    out: list[list[int]] = []
    for s in sorted(seeds):
        if out and s == out[-1][1] + 1:
            out[-1][1] = s
        else:
            out.append([s, s])
    return ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in out)


def _default_pivot(record: dict) -> float:
    """The default interval's pivot of a --dump record (older dumps have no z_default: profile or linearised)."""
    if "z_default" in record:
        return float(record["z_default"])
    return float(record["z_prof"] if record["default"] == "profile" else record["z_lin"])


def pool(paths: list[str], split: list[str] | None = None) -> str:
    """The default interval's coverage pooled over the campaigns that ``--dump`` wrote to ``paths`` (pieces run
    with disjoint seed ranges; a seed seen twice counts once), with its binomial sd, the law of 2 ln LR at
    the truth (z_prof^2: its 68.3 % and 95 % quantiles, chi^2(1)'s being 1 and 3.84), and the split by the
    'neither interval' warning.  ``split`` (a parameter's name, then edges): a second table splits the
    campaigns by where the fit put that parameter (the warned ones apart), e.g. ["eta2", "0", "0.99"]."""
    records: dict[tuple[str, int, str], dict[int, dict]] = {}
    for path in paths:
        with open(path, encoding="utf-8") as lines:
            for line in lines:
                r = json.loads(line)
                records.setdefault((r["truth"], r["fills"], r["param"]), {})[r["seed"]] = r
    out = ["| truth | fills | parameter | seeds | campaigns | default 68 % | default 95 % | rms z "
           "| 2 ln LR at the truth: 68.3 %, 95 % quantiles | warned | its 68 %, 95 % | vouched for | its 68 %, 95 % "
           "| silent 95 % misses |", "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (label, fills, name), by_seed in records.items():
        rs = list(by_seed.values())
        z = np.array([_default_pivot(r) for r in rs])
        warned = np.array([bool(r["neither"]) for r in rs])
        n = z.size

        def cover(m: np.ndarray, z: np.ndarray = z) -> str:
            return (f"{100 * np.mean(np.abs(z[m]) <= 1.0):.1f} %, {100 * np.mean(np.abs(z[m]) <= Z[0.95]):.1f} %"
                    if m.any() else "-")

        c68, c95 = (float(np.mean(np.abs(z) <= Z[lv])) for lv in LEVELS)
        s68, s95 = (100 * math.sqrt(lv * (1 - lv) / n) for lv in LEVELS)
        w = np.array([r["z_prof"] ** 2 for r in rs])
        q68, q95 = np.quantile(w, LEVELS)
        silent = int(np.sum(~warned & (np.abs(z) > Z[0.95])))
        rms = math.sqrt(float(np.mean(z * z)))
        out.append(f"| {label} | {fills} | {name} | {_seed_ranges(list(by_seed))} | {n} "
                   f"| {100 * c68:.1f} +- {s68:.1f} % | {100 * c95:.1f} +- {s95:.1f} % | {rms:.2f} "
                   f"| {q68:.2f}, {q95:.2f} "
                   f"| {int(warned.sum())} | {cover(warned)} | {int((~warned).sum())} | {cover(~warned)} | {silent} |")
    if split:
        out += ["", f"| truth | fills | parameter | campaigns (fitted {split[0]}) | campaigns | share | default 68 % "
                f"| default 95 % | mean 2 ln LR at the truth |", "|---|---:|---|---|---:|---:|---:|---:|---:|"]
        edges = [-math.inf, *(float(e) for e in split[1:]), math.inf]
        for (label, fills, name), by_seed in records.items():
            rs = list(by_seed.values())
            fitted = np.array([r["params"].get(split[0], math.nan) for r in rs])
            warned = np.array([bool(r["neither"]) for r in rs])
            z = np.array([_default_pivot(r) for r in rs])
            w = np.array([r["z_prof"] ** 2 for r in rs])
            groups = [("warned 'neither interval'", warned)] + [
                (f"{lo:g} <= {split[0]} < {hi:g}", ~warned & (fitted >= lo) & (fitted < hi))
                for lo, hi in zip(edges[:-1], edges[1:])]
            for what, m in groups:
                if m.any():
                    c68, c95 = (100 * float(np.mean(np.abs(z[m]) <= Z[lv])) for lv in LEVELS)
                    out.append(f"| {label} | {fills} | {name} | {what} | {int(m.sum())} | {100 * m.mean():.1f} % "
                               f"| {c68:.1f} % | {c95:.1f} % | {float(np.mean(w[m])):.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=300)
    ap.add_argument("--fills", type=int, nargs="+", default=[1, 30])
    ap.add_argument("--models", nargs="+", default=["janssen", "osl", "elastic", "osl2d"],
                    choices=["janssen", "osl", "elastic", "osl2d"])
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--only", default="", metavar="TEXT", help="only the truths whose label contains TEXT "
                    "(e.g. 'row 4')")
    ap.add_argument("--calibrate", type=int, default=0, metavar="B",
                    help="also the profiles at likelihood-ratio thresholds calibrated by B parametric-bootstrap "
                         "replicates per fit (/fits?intervals=calibrated uses 59; OSL: tens of seconds per fit)")
    ap.add_argument("--fast", action="store_true",
                    help="the pivots without the served intervals (no profile limits searched; more starts along "
                         "OSL's valley in place of the profiles' restarts): about 5 times quicker for OSL; the "
                         "'served interval' lines then count value -+ z stderr")
    ap.add_argument("--dump", default="", metavar="FILE",
                    help="append one JSON line per campaign and parameter (seed, estimate, stderr, pivots, "
                         "whether the fit warned) to FILE, for a closer look at the misses")
    ap.add_argument("--pool", nargs="+", default=[], metavar="FILE",
                    help="run nothing: pool the campaigns that --dump wrote to these files (pieces with disjoint "
                         "seed ranges) and print the default interval's coverage over all of them")
    ap.add_argument("--split", nargs="+", default=None, metavar="NAME_OR_EDGE",
                    help="with --pool: also split the campaigns by where the fit put parameter NAME, at these edges "
                         "(e.g. --split eta2 0 0.99)")
    args = ap.parse_args()
    if args.pool:
        print(pool(args.pool, args.split))
        return
    print(table(run(args.seeds, args.fills, tuple(args.models), args.first_seed, args.only, args.calibrate,
                    args.fast, args.dump)))


if __name__ == "__main__":
    main()
