"""Sequential design of a campaign: which fills to make next, and what each would buy.

Given the ensemble so far at one density (points at poured masses M_t and overloads Q, each with
n fills and a dispersion Delta) and the current fits of a *reference* model (OSL: its free
parameters theta = (eta1, eta2) are what the lab wants to pin down) and of its *rivals* (Janssen,
the elastic column, ...), every candidate fill batch c = (M_t, Q, k fills) is scored by two
expected gains, both computed from the fits at hand (locally optimal design):

* Precision (D-optimality).  With g_i = d M_e(M_t_i, Q_i) / d theta (central differences of the
  reference model, taken as the fits' standard errors take them: models.fitting.model_jacobian_g)
  and w_i = n_i / Delta_i^2, the Fisher information of the campaign is F = sum_i w_i g_i g_i^T.
  k fills at c add k g_c g_c^T / Delta_c^2.  The area of the parameters' error ellipse scales as
  det(F)^(-1/2), so the batch shrinks it by the factor ``ellipse_area_ratio`` =
  sqrt(det F / det(F + dF)); ``eta2_stderr_after`` is sqrt((F + dF)^-1)[eta2, eta2]].
* Discrimination (T-optimality, Atkinson & Fedorov).  If the reference model is right, the
  expected chi-square gap between a rival r and the reference grows by k d_c^2 / Delta_c^2 with
  d_c = M_ref(c) - M_r(c) (the rival's refit absorbs part of it, so this is an upper bound).
  The chi-square gap is the BIC gap up to the parameter penalty, so it is reported as the
  expected increase of Delta BIC = BIC_r - BIC_ref.

Delta at a candidate (and at points with fewer than ``MIN_FILLS_FOR_OWN_SPREAD`` fills, whose own
spread says little) comes from a dispersion line Delta(M_e) = a + b M_e fitted to all the points
with two or more fills, pooled, with a, b >= 0 (the paper's Fig. 1, inset (a), shows Delta
growing with M_e).

A batch's bench time is k times the rig's measured time per fill (passed in).  Proposals are ranked
by progress per bench hour towards two targets: the eta2 standard error (default 0.03) and a
decisive Delta BIC against every rival (default 10, "very strong" on Kass & Raftery's scale).
Progress on precision is the fraction of the remaining log-distance to the target the batch closes;
on discrimination the fraction of the missing Delta BIC it supplies for the weakest rival.

Units: masses in g, density in g/cm3, diameter in cm, angles in deg, times in s.  Pure numerics.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import nnls

from ._checks import require_positive
from .fitting import model_jacobian_g
from .prediction import predict

MIN_FILLS_FOR_OWN_SPREAD = 5  # below this a point's sample std is too noisy (its rel. error > ~35 %)
DELTA_MIN_G = 1e-3  # the balance's readability
PREDICT_JACOBIAN_STEP = 1e-3  # relative, for jacobian="predict"; OSL errors stable to 1 % for steps 1e-6..3e-3


@dataclass(frozen=True)
class DesignPoint:
    """One ensemble point of the campaign so far."""

    mass_total_g: float
    overload_g: float
    mass_apparent_g: float
    fills: int
    delta_g: float  # the fills' sample standard deviation (0 for a single fill)


@dataclass(frozen=True)
class ModelFit:
    """A model with its current parameters (canonical names, as ``fit_model`` returns them)."""

    model: str
    params: Mapping[str, float]
    free: tuple[str, ...] = ()  # the fitted parameters (the reference's define the precision target)


@dataclass(frozen=True)
class Targets:
    """When the campaign is done: eta2 to this standard error, and this Delta BIC against every rival."""

    stderr: Mapping[str, float] = field(default_factory=lambda: {"eta2": 0.03})
    delta_bic: float = 10.0


@dataclass(frozen=True)
class Proposal:
    """k fills at (M_t, Q): what they are expected to buy and what they cost at the bench."""

    mass_total_g: float
    overload_g: float
    fills: int
    expected_gain: dict[str, float]
    bench_time_s: float
    score_per_hour: float


@dataclass(frozen=True)
class Plan:
    """The ranked proposals and the state they start from."""

    density_g_cm3: float
    proposals: tuple[Proposal, ...]
    current: dict[str, float]  # stderr of each free parameter, Delta BIC against each rival
    spread_line_g: tuple[float, float]  # (a, b) of Delta = a + b M_e
    basis: str


def spread_line(points: Sequence[DesignPoint]) -> tuple[float, float]:
    """Fit Delta = a + b M_e to every point with two or more fills (weights n - 1); returns (a, b) in g, 1.

    Pooling the points is what makes the line worth more than any one point's spread: twelve points
    of three fills give 24 degrees of freedom.  With fewer than two such points, Delta = 0.05 g +
    0.02 M_e is assumed (a typical bead pack; the plan's basis says so)."""
    pooled = [p for p in points if p.fills >= 2]
    if len({round(p.mass_apparent_g, 6) for p in pooled}) < 2:
        return 0.05, 0.02
    x = np.array([p.mass_apparent_g for p in pooled])
    y = np.array([p.delta_g for p in pooled])
    w = np.sqrt(np.array([p.fills - 1.0 for p in pooled]))
    # a, b >= 0: a negative intercept would give the shortest columns a vanishing spread (and an
    # absurd weight), a falling slope is noise
    (a, b), _ = nnls(np.column_stack([np.ones_like(x), x]) * w[:, None], y * w)
    return float(a), float(b)


def point_delta_g(point: DesignPoint, line: tuple[float, float]) -> float:
    """Delta to weight a point with: its own spread when it has enough fills, else the line's."""
    if point.fills >= MIN_FILLS_FOR_OWN_SPREAD and point.delta_g > 0.0:
        return max(point.delta_g, DELTA_MIN_G)
    return max(line[0] + line[1] * max(point.mass_apparent_g, 0.0), DELTA_MIN_G)


def propose_fills(
    points: Sequence[DesignPoint],
    *,
    reference: ModelFit,
    rivals: Sequence[ModelFit],
    density_g_cm3: float,
    diameter_cm: float,
    phi_w_deg: float,
    candidates: Sequence[tuple[float, float]],
    fills_per_proposal: int = 5,
    time_per_fill_s: float,
    targets: Targets | None = None,
    count: int = 5,
    jacobian: str = "solver",
) -> Plan:
    """Rank candidate batches of ``fills_per_proposal`` fills at each (M_t, Q) of ``candidates``.

    Candidates where the reference model's value is not converged (past its validity depths, or an
    overload the model cannot carry) are left out: a fill there would test nothing.  Raises
    ValueError for bad input (no points, no free parameters, bad numbers).  ``jacobian``: "solver" (default:
    the derivatives the fits' errors use, see ``_jacobian``) or "predict" (central differences at predict's
    default resolution, the planner's former ones; for comparison, benchmarks/bench_plan.py)."""
    if jacobian not in ("solver", "predict"):
        raise ValueError(f"jacobian={jacobian!r} must be 'solver' or 'predict'")
    require_positive("time_per_fill_s", time_per_fill_s, "s")
    if fills_per_proposal < 1:
        raise ValueError(f"fills_per_proposal {fills_per_proposal} must be >= 1")
    if not points:
        raise ValueError("no ensemble points: acquire a pilot series first")
    free = reference.free or tuple(reference.params)
    targets = targets or Targets()
    column: dict[str, Any] = dict(density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg)
    line = spread_line(points)

    m_t = np.array([p.mass_total_g for p in points])
    q = np.array([p.overload_g for p in points])
    point_delta = np.array([point_delta_g(p, line) for p in points])
    fills = np.array([p.fills for p in points], float)
    weights = fills / point_delta**2
    fisher = _fisher(_jacobian(reference, free, m_t, q, column, point_delta / np.sqrt(fills), jacobian), weights)

    if not candidates:
        raise ValueError("no candidate fills given")
    cand_m = np.array([c[0] for c in candidates], float)
    cand_q = np.array([c[1] for c in candidates], float)
    ref = predict(reference.model, reference.params, mass_total_g=cand_m, overload_g=cand_q, **column)
    ok = ref.converged & np.isfinite(ref.mass_apparent_g)
    cand_m, cand_q, ref_me = cand_m[ok], cand_q[ok], ref.mass_apparent_g[ok]
    if cand_m.size == 0:
        raise ValueError("no candidate fill lies where the reference model converges")
    cand_delta = np.maximum(line[0] + line[1] * np.maximum(ref_me, 0.0), DELTA_MIN_G)
    cand_g = _jacobian(reference, free, cand_m, cand_q, column, cand_delta / math.sqrt(fills_per_proposal), jacobian)
    rival_me = {r.model: predict(r.model, r.params, mass_total_g=cand_m, overload_g=cand_q, **column).mass_apparent_g
                for r in rivals}

    current = _current_state(points, reference, rivals, free, fisher, line, column)
    k = fills_per_proposal
    hours = k * time_per_fill_s / 3600.0
    proposals = []
    for j in range(cand_m.size):
        gain: dict[str, float] = {}
        added = fisher + k * np.outer(cand_g[j], cand_g[j]) / cand_delta[j] ** 2
        gain["ellipse_area_ratio"] = _area_ratio(fisher, added)
        after = _stderr(added, free)
        for name in free:
            gain[f"{name}_stderr_after"] = after[name]
        for r in rivals:
            gain[f"delta_bic_{r.model}"] = float(k * ((ref_me[j] - rival_me[r.model][j]) / cand_delta[j]) ** 2)
        progress = _progress(current, after, gain, targets, rivals)
        proposals.append(Proposal(mass_total_g=float(cand_m[j]), overload_g=float(cand_q[j]), fills=k,
                                  expected_gain=gain, bench_time_s=k * time_per_fill_s,
                                  score_per_hour=progress / hours))
    # ties (a target reached by several batches) go to the larger precision gain
    proposals.sort(key=lambda p: (-p.score_per_hour, p.expected_gain["ellipse_area_ratio"]))
    basis = (f"locally optimal design at the current {reference.model} fit ({_fmt(reference.params)}); "
             f"precision by D-optimality on ({', '.join(free)}), discrimination by the expected chi-square gap "
             f"to {', '.join(r.model for r in rivals) or 'no rival'} (an upper bound: rivals refit); "
             f"Delta = {line[0]:.3g} g + {line[1]:.3g} M_e pooled over the points with >= 2 fills (a point's own "
             f"spread from {MIN_FILLS_FOR_OWN_SPREAD} fills); "
             f"bench time {time_per_fill_s:.0f} s per fill; ranked by progress per bench hour towards "
             f"{_fmt(dict(targets.stderr))} and Delta BIC >= {targets.delta_bic:g}")
    return Plan(density_g_cm3=density_g_cm3, proposals=tuple(proposals[:count]), current=current,
                spread_line_g=line, basis=basis)


def candidate_grid(masses_g: Sequence[float], overloads_g: Sequence[float], *,
                   overload_mass_total_max_g: float = math.inf) -> list[tuple[float, float]]:
    """Every (M_t, Q) the rig can make: Q = 0 at every mass, Q > 0 up to the piston's mass limit."""
    return [(float(m), float(q)) for q in overloads_g for m in masses_g
            if q == 0.0 or m <= overload_mass_total_max_g]


def _jacobian(fit: ModelFit, free: Sequence[str], m_t: np.ndarray, q: np.ndarray, column: dict,
              error_g: np.ndarray, how: str = "solver") -> np.ndarray:
    """d M_e / d theta as the fits' standard errors take it (models.fitting.model_jacobian_g): at a solver
    resolution where the values are accurate to a small share of ``error_g``, the error each point or
    batch is weighed with.  ``how="predict"``: at predict's default resolution, which leaves the
    derivatives ~6 % off near front returns though the values are converged (tests/test_models/test_design.py)."""
    if how == "solver":
        jac, _ = model_jacobian_g(fit.model, fit.params, free, m_t, error_g, overload_g=q, **column)
        return jac
    cols = []
    for name in free:
        h = PREDICT_JACOBIAN_STEP * max(abs(fit.params[name]), 1e-2)
        up = predict(fit.model, {**fit.params, name: fit.params[name] + h}, mass_total_g=m_t, overload_g=q,
                     **column).mass_apparent_g
        down = predict(fit.model, {**fit.params, name: fit.params[name] - h}, mass_total_g=m_t, overload_g=q,
                       **column).mass_apparent_g
        cols.append((up - down) / (2.0 * h))
    return np.column_stack(cols)


def _fisher(jac: np.ndarray, weights: np.ndarray) -> np.ndarray:
    return (jac * weights[:, None]).T @ jac


def _area_ratio(before: np.ndarray, after: np.ndarray) -> float:
    det_before, det_after = np.linalg.det(before), np.linalg.det(after)
    if det_before <= 0.0:  # not yet identifiable: any information is a full gain
        return 0.0
    if not det_after > 0.0:  # the added information dwarfs the current one and its det cancels to 0 (GET
        return 0.0  # /plan?overloads_g=265636040 divided by zero): the ellipse shrinks to nothing
    return float(math.sqrt(det_before / det_after))


def _stderr(fisher: np.ndarray, free: Sequence[str]) -> dict[str, float]:
    try:
        cov = np.linalg.inv(fisher)
    except np.linalg.LinAlgError:
        return {name: math.inf for name in free}
    return {name: float(math.sqrt(cov[i, i])) if cov[i, i] > 0 else math.inf for i, name in enumerate(free)}


def _current_state(points, reference, rivals, free, fisher, line, column) -> dict[str, float]:
    m_t = np.array([p.mass_total_g for p in points])
    q = np.array([p.overload_g for p in points])
    m_e = np.array([p.mass_apparent_g for p in points])
    sem = np.array([point_delta_g(p, line) / math.sqrt(p.fills) for p in points])

    def chi2(fit: ModelFit) -> float:
        values = predict(fit.model, fit.params, mass_total_g=m_t, overload_g=q, **column).mass_apparent_g
        return float(np.sum(((m_e - values) / sem) ** 2))

    state = {f"{name}_stderr": v for name, v in _stderr(fisher, free).items()}
    ref_bic = chi2(reference) + len(free) * math.log(len(points))
    for r in rivals:
        state[f"delta_bic_{r.model}"] = chi2(r) + len(r.free or r.params) * math.log(len(points)) - ref_bic
    return state


def _progress(current: dict[str, float], after: dict[str, float], gain: dict[str, float], targets: Targets,
              rivals: Sequence[ModelFit]) -> float:
    progress = 0.0
    for name, target in targets.stderr.items():
        now = current.get(f"{name}_stderr", math.inf)
        if name in after and now > target:
            if not math.isfinite(now):
                progress += 1.0 if math.isfinite(after[name]) else 0.0
            elif 0.0 < after[name] < math.inf:  # inf: the added information made the matrix numerically singular
                progress += min(1.0, max(0.0, math.log(now / after[name]) / math.log(now / target)))
    if rivals:
        weakest = min(rivals, key=lambda r: current[f"delta_bic_{r.model}"])
        missing = targets.delta_bic - current[f"delta_bic_{weakest.model}"]
        if missing > 0.0:
            progress += min(1.0, gain[f"delta_bic_{weakest.model}"] / missing)
    return progress


def _fmt(values: Mapping[str, float]) -> str:
    return ", ".join(f"{k} {v:.4g}" for k, v in values.items())
