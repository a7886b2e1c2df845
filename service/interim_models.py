"""Stand-in for the part of the ``models`` API that has not landed on main yet.

The service is written against the models contract (``build_ensemble``, ``fit_model``,
``predict``, ``collapse``, ``overshoot``, ``MODELS``); until ``models.fit_model`` exists,
``service/analysis.py`` uses this module instead, with the same names and result fields, for
the two closed-form models (Janssen, empirical) that ``models`` already provides.  It is
deleted once the real API lands; it contains no physics of its own beyond calling
``models.janssen_*`` / ``models.empirical_*``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy.optimize import least_squares

import models


@dataclass(frozen=True)
class ParamSpec:
    name: str
    unit: str
    description: str
    bounds: tuple[float, float]
    start: float


@dataclass(frozen=True)
class ModelSpec:
    name: str
    version: str
    description: str
    params: tuple[ParamSpec, ...]
    default_free: tuple[str, ...]


MODELS: dict[str, ModelSpec] = {
    "janssen": ModelSpec("janssen", "janssen/1", "Janssen: M_e = M_inf (1 - exp(-x)) + Q exp(-x)",
                         (ParamSpec("m_inf_g", "g", "saturation mass M_inf", (1e-3, 1e6), 60.0),),
                         ("m_inf_g",)),
    "empirical": ModelSpec("empirical", "vanel-clement-candidate/1",
                           "Janssen above an unscreened bottom mass M_b (candidate form)",
                           (ParamSpec("m_inf_g", "g", "Janssen part M_inf", (1e-3, 1e6), 50.0),
                            ParamSpec("m_b_g", "g", "unscreened bottom mass M_b", (0.0, 1e6), 5.0)),
                           ("m_inf_g", "m_b_g")),
}


@dataclass(frozen=True)
class RunCurve:
    run_id: int
    mass_total_g: float
    overload_g: float
    density_g_cm3: Any
    mass_apparent_g: Any


@dataclass(frozen=True)
class EnsemblePoint:
    mass_total_g: float
    overload_g: float
    mass_apparent_g: float
    delta_g: float
    sem_g: float
    n: int
    run_ids: tuple[int, ...]


@dataclass(frozen=True)
class Ensemble:
    points: tuple[EnsemblePoint, ...]
    skipped: tuple[tuple[int, str], ...]


def _at_density(curve: RunCurve, rho: float) -> float | None:
    d, m = np.asarray(curve.density_g_cm3, float), np.asarray(curve.mass_apparent_g, float)
    for i in range(len(d) - 1):
        lo, hi = sorted((d[i], d[i + 1]))
        if lo <= rho <= hi:
            w = 0.0 if hi == lo else (rho - d[i]) / (d[i + 1] - d[i])
            return float(m[i] + w * (m[i + 1] - m[i]))
    return None


def build_ensemble(curves: list[RunCurve], *, density_g_cm3: float, mass_tolerance_g: float = 0.5) -> Ensemble:
    values, skipped = [], []
    for c in curves:
        v = _at_density(c, density_g_cm3)
        if v is None:
            skipped.append((c.run_id, f"densities do not bracket {density_g_cm3:g} g/cm3"))
        else:
            values.append((c.overload_g, c.mass_total_g, v, c.run_id))
    groups: list[list[tuple]] = []
    for item in sorted(values):
        g = groups[-1] if groups else None
        if g and abs(item[0] - g[0][0]) <= mass_tolerance_g and abs(item[1] - g[0][1]) <= mass_tolerance_g:
            g.append(item)
        else:
            groups.append([item])
    return Ensemble(tuple(_point(g) for g in groups), tuple(skipped))


def _point(group: list[tuple]) -> EnsemblePoint:
    m = np.array([g[2] for g in group])
    delta = float(np.std(m, ddof=1)) if len(m) > 1 else 0.0
    return EnsemblePoint(float(np.mean([g[1] for g in group])), float(np.mean([g[0] for g in group])),
                         float(m.mean()), delta, delta / math.sqrt(len(m)), len(m), tuple(g[3] for g in group))


@dataclass(frozen=True)
class Prediction:
    mass_apparent_g: np.ndarray
    converged: np.ndarray
    m_inf_g: float
    valid_up_to_mass_total_g: float = math.inf
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        return {"mass_apparent_g": self.mass_apparent_g.tolist(), "converged": self.converged.tolist(),
                "m_inf_g": self.m_inf_g, "warnings": list(self.warnings)}


def predict(model: str, params: dict, *, mass_total_g: Any, overload_g: Any = 0.0, density_g_cm3: float,
            diameter_cm: float, phi_w_deg: float, dimension: int = 3, axis_length_cm: float = 0.0) -> Prediction:
    m_t = np.atleast_1d(np.asarray(mass_total_g, float))
    q = np.broadcast_to(np.asarray(overload_g, float), m_t.shape)
    if model == "janssen":
        m_inf = params.get("m_inf_g") or models.janssen_m_inf_g(
            k=params["k"], density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg,
            dimension=dimension)
        me = [models.janssen_apparent_mass_g([mt], m_inf_g=m_inf, overload_g=qq)[0] for mt, qq in zip(m_t, q)]
    elif model == "empirical":
        m_inf = models.empirical_m_inf_g(m_inf_g=params["m_inf_g"], m_b_g=params["m_b_g"])
        me = [models.empirical_apparent_mass_g([mt], m_inf_g=params["m_inf_g"], m_b_g=params["m_b_g"],
                                               overload_g=qq)[0] for mt, qq in zip(m_t, q)]
    else:
        raise ValueError(f"model={model!r} is not available yet; use one of {', '.join(MODELS)}")
    return Prediction(np.asarray(me, float), np.ones(m_t.shape, bool), float(m_inf))


@dataclass(frozen=True)
class FitResult:
    model: str
    params: dict
    stderr: dict
    bootstrap_stderr: dict
    e: float
    n: int
    residuals: tuple
    model_values_g: tuple
    success: bool
    message: str
    m_inf_g: float
    derived: dict = field(default_factory=dict)
    converged: tuple = ()
    warnings: tuple = ()

    def to_dict(self) -> dict:
        return asdict(self)


def fit_model(model: str, mass_total_g: Any, mass_apparent_g: Any, delta_g: Any, *, density_g_cm3: float,
              diameter_cm: float, phi_w_deg: float, overload_g: Any = 0.0, fixed: dict | None = None,
              free: Any = None, start: dict | None = None, bounds: dict | None = None,
              delta_floor_g: float | None = None, bootstrap: int = 0, seed: int | None = None) -> FitResult:
    spec = MODELS.get(model)
    if spec is None:
        raise ValueError(f"model={model!r} is not available yet; use one of {', '.join(MODELS)}")
    m_t, m_e, d = (np.asarray(a, float) for a in (mass_total_g, mass_apparent_g, delta_g))
    positive = d[d > 0]
    floor = delta_floor_g if delta_floor_g is not None else max(0.05 * float(np.median(positive)) if
                                                                 positive.size else 1.0, 1e-3)
    sigma = np.maximum(d, floor)
    rig = dict(overload_g=overload_g, density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg)
    names = [p.name for p in spec.params]

    def residual(x: np.ndarray) -> np.ndarray:
        pred = predict(model, dict(zip(names, x)), mass_total_g=m_t, **rig)
        return (m_e - pred.mass_apparent_g) / sigma

    x0 = [max(p.start, float(np.max(m_e)) if p.name == "m_inf_g" else p.start) for p in spec.params]
    lo, hi = zip(*(p.bounds for p in spec.params))
    sol = least_squares(residual, x0, bounds=(lo, hi))
    r = sol.fun
    dof = max(len(r) - len(names), 1)
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * float(r @ r) / dof
        err = {n: float(math.sqrt(max(cov[i, i], 0.0))) for i, n in enumerate(names)}
    except np.linalg.LinAlgError:
        err = {n: None for n in names}
    params = {n: float(v) for n, v in zip(names, sol.x)}
    values = predict(model, params, mass_total_g=m_t, **rig)
    derived = {}
    if model == "janssen":
        derived["k"] = models.janssen_k(m_inf_g=params["m_inf_g"], density_g_cm3=density_g_cm3,
                                        diameter_cm=diameter_cm, phi_w_deg=phi_w_deg)
    return FitResult(model, params, err, {}, float(math.sqrt(np.mean(r**2))), len(r), tuple(r.tolist()),
                     tuple(values.mass_apparent_g.tolist()), bool(sol.success), str(sol.message),
                     values.m_inf_g, derived, tuple([True] * len(r)), ())


def collapse(model: str, params: dict, *, mass_total_g: Any, mass_apparent_g: Any, overload_g: Any,
             density_g_cm3: float, diameter_cm: float, phi_w_deg: float) -> np.ndarray:
    gravity = predict(model, params, mass_total_g=mass_total_g, overload_g=0.0, density_g_cm3=density_g_cm3,
                      diameter_cm=diameter_cm, phi_w_deg=phi_w_deg).mass_apparent_g
    return (np.asarray(mass_apparent_g, float) - gravity) / np.asarray(overload_g, float)
