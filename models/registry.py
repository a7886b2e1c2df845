"""The models by name: parameters (units, bounds, start), defaults, and one evaluator each.

Every evaluator has the same shape: ``evaluate(params, column, mass_total_g, overload_g, options)``
returns an :class:`Evaluation` in grams, with per-point ``converged`` flags.  ``predict`` and
``fit_model`` go through this table only, so a new model is one entry here: a function making its
``ModelSpec`` (which imports the model's own modules) and its name in ``MODELS``, which makes a spec when it
is first looked up.  So ``daq predict --model osl`` imports OSL's modules and no other model's.

A closed-form model (Janssen, IFE's slice form, the empirical model) also has ``evaluate_floats``:
the same evaluator on floats (tuples in, tuples out), which ``predict`` uses; its array
``evaluate`` (fits) is that one mapped over arrays, so each model's equation is written once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, NamedTuple

from models.osl import DEFAULT_RESOLUTION, DEFAULT_TOLERANCE

from ._checks import require_in_range, require_non_negative, require_positive
from ._frozen import Frozen

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from models.osl.solver import TensionCheck

# The heavy solvers (OSL's lattice march and IFE's characteristics compiled by numba, the elastic
# finite elements on scikit-fem and scipy.sparse), and numpy itself, are imported by the evaluators
# that use them, and each model's own modules by the function making its spec, not here: evaluating
# Janssen, or listing the models, stays cheap (benchmarks/bench_cli_startup.py).  The records below are
# ``models._frozen`` classes, not dataclasses: the ``dataclasses`` module and the making of the classes
# cost a one-shot prediction some 15 ms.


class Column(Frozen):
    """The rig and packing a model is evaluated for (units in the names); ValueError naming a bad value."""

    _fields = ("density_g_cm3", "diameter_cm", "phi_w_deg", "dimension")
    density_g_cm3: float
    diameter_cm: float
    phi_w_deg: float
    dimension: int
    _mu_w: float  # made once, by __init__ (no field)

    def __init__(self, density_g_cm3: float, diameter_cm: float, phi_w_deg: float, dimension: int = 3) -> None:
        require_positive("density_g_cm3", density_g_cm3, "g/cm3")
        require_positive("diameter_cm", diameter_cm, "cm")
        phi = require_in_range("phi_w_deg", phi_w_deg, 0.0, 90.0, "deg", open_low=True, open_high=True)
        if dimension not in (2, 3):
            raise ValueError(f"dimension={dimension!r} must be 2 or 3")
        self._set(density_g_cm3=density_g_cm3, diameter_cm=diameter_cm, phi_w_deg=phi_w_deg, dimension=dimension,
                  _mu_w=math.tan(math.radians(phi)))  # = janssen.wall_friction(phi_w_deg), bit for bit

    @property
    def mu_w(self) -> float:
        """Wall friction coefficient mu_w = tan(phi_w)."""
        return self._mu_w


class Options(Frozen):
    """Numerical options (OSL-3D and the elastic models; ignored by the closed-form models).  The defaults
    are class attributes: ``Options.resolution`` is the default resolution."""

    _fields = ("axis_length_cm", "resolution", "tolerance", "diagnostics", "estimates", "top", "bottom")
    axis_length_cm: float = 0.0
    resolution: int = DEFAULT_RESOLUTION
    tolerance: float = DEFAULT_TOLERANCE
    diagnostics: bool = True  # fits switch the OSL diagnostics off (they only need the values)
    estimates: bool = True  # False: OSL values only (an optimiser's residuals), no errors, nothing flagged converged
    top: str = "free"  # elastic models: 'free' (uniform overload pressure) or 'piston' (rigid)
    bottom: str = "frictionless"  # elastic models: the rigid plate, 'frictionless' or 'rough'

    def __init__(self, axis_length_cm: float = 0.0, resolution: int = DEFAULT_RESOLUTION,
                 tolerance: float = DEFAULT_TOLERANCE, diagnostics: bool = True, estimates: bool = True,
                 top: str = "free", bottom: str = "frictionless") -> None:
        self._set(axis_length_cm=axis_length_cm, resolution=resolution, tolerance=tolerance, diagnostics=diagnostics,
                  estimates=estimates, top=top, bottom=bottom)


class Evaluation(Frozen):
    """A model's apparent masses for given poured masses and overloads, with validity (arrays, or
    tuples from an ``evaluate_floats``).  Compared by identity (it holds arrays: == by value would compare
    them elementwise and fail)."""

    _fields = ("mass_apparent_g", "converged", "m_inf_g", "valid_up_to_mass_total_g", "derived", "warnings",
               "error_g", "in_range")
    __eq__ = object.__eq__
    __hash__ = object.__hash__
    mass_apparent_g: NDArray[np.float64] | Sequence[float]
    converged: NDArray[np.bool_] | Sequence[bool]
    m_inf_g: float
    valid_up_to_mass_total_g: float
    derived: Mapping[str, float]
    warnings: tuple[str, ...]
    error_g: NDArray[np.float64] | None  # estimated numerical error of each value (None: exact)
    in_range: NDArray[np.bool_] | None  # inside the model's trustworthy range (None: everywhere)

    def __init__(self, mass_apparent_g: NDArray[np.float64] | Sequence[float],
                 converged: NDArray[np.bool_] | Sequence[bool], m_inf_g: float,
                 valid_up_to_mass_total_g: float = math.inf, derived: Mapping[str, float] | None = None,
                 warnings: tuple[str, ...] = (), error_g: NDArray[np.float64] | None = None,
                 in_range: NDArray[np.bool_] | None = None) -> None:
        self._set(mass_apparent_g=mass_apparent_g, converged=converged, m_inf_g=m_inf_g,
                  valid_up_to_mass_total_g=valid_up_to_mass_total_g, derived={} if derived is None else derived,
                  warnings=warnings, error_g=error_g, in_range=in_range)


class ParamSpec(NamedTuple):
    """One parameter: name (with unit suffix where it has one), unit, meaning, fit bounds, start.  (The specs are
    named tuples, made once at import: a dataclass costs every process that predicts about a millisecond to make.)"""

    name: str
    unit: str
    description: str
    bounds: tuple[float, float]
    start: float | None  # None: taken from the column when not given (IFE's phi_w_deg)


Evaluator = Callable[[dict[str, float], Column, "NDArray[np.float64]", "NDArray[np.float64]", Options], Evaluation]
# None: the float path does not hold this request (OSL's table), ``evaluate`` answers it
FloatEvaluator = Callable[[dict[str, float], Column, Sequence[float], Sequence[float], Options], Evaluation | None]
Normaliser = Callable[[Mapping[str, float], Column], dict[str, float]]


class ModelSpec(NamedTuple):
    """A model: its parameters, which are fitted by default, and how to evaluate it."""

    name: str
    version: str
    description: str
    params: tuple[ParamSpec, ...]
    default_free: tuple[str, ...]
    evaluate: Evaluator
    normalise: Normaliser  # accepts alternative parametrisations, returns the canonical params
    column_bounds: Callable[[Column], dict[str, tuple[float, float]]] | None = None  # e.g. mu_w eta2 < 1
    # Why the model is not fitted on this column (None: it is), e.g. where each value would take seconds.
    fit_refusal: Callable[[Column], str | None] | None = None
    # ``evaluate`` on floats, no numpy: the closed forms, and OSL where its table holds a small request
    evaluate_floats: FloatEvaluator | None = None

    @property
    def param_names(self) -> tuple[str, ...]:
        """Names of the model's parameters, in declaration order."""
        return tuple(p.name for p in self.params)

    def param(self, name: str) -> ParamSpec:
        """Return the parameter called ``name`` (ValueError naming the valid ones if there is none)."""
        for p in self.params:
            if p.name == name:
                return p
        raise ValueError(f"model {self.name!r} has no parameter {name!r}; its parameters are {self.param_names}")


def _on_arrays(evaluate_floats: FloatEvaluator) -> Evaluator:
    """The array evaluator of a closed-form model: its float evaluator, with arrays in and out."""

    def evaluate(params, column, m_t, q, options) -> Evaluation:
        import numpy as np

        ev = evaluate_floats(params, column, m_t.tolist(), q.tolist(), options)
        assert ev is not None  # a closed form answers every request
        return ev.replace(mass_apparent_g=np.array(ev.mass_apparent_g, dtype=np.float64),
                          converged=np.array(ev.converged, dtype=bool))

    return evaluate


def _exactly(given: Mapping[str, float], names: tuple[str, ...], model: str, alternatives: str = "") -> None:
    unknown = sorted(set(given) - set(names))
    if unknown:
        hint = f" (or {alternatives})" if alternatives else ""
        raise ValueError(f"{model}: unknown parameter(s) {unknown}; expected {list(names)}{hint}")


# --- Janssen -------------------------------------------------------------------------------

def _janssen_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    from models import janssen

    if "k" in given and "m_inf_g" not in given:
        _exactly(given, ("k",), "janssen", "m_inf_g")
        m_inf = janssen.janssen_m_inf_g(k=given["k"], density_g_cm3=column.density_g_cm3,
                                        diameter_cm=column.diameter_cm, phi_w_deg=column.phi_w_deg,
                                        dimension=column.dimension)
        return {"m_inf_g": m_inf}
    _exactly(given, ("m_inf_g",), "janssen", "k")
    if "m_inf_g" not in given:
        raise ValueError("janssen needs m_inf_g (g) or k")
    return {"m_inf_g": require_positive("m_inf_g", given["m_inf_g"], "g")}


def _janssen_floats(params, column, m_t, q, options) -> Evaluation:
    from models import janssen

    m_inf = params["m_inf_g"]
    m_e = tuple(janssen.janssen_point_g(m, m_inf, load) for m, load in zip(m_t, q, strict=True))
    k = janssen.janssen_k(m_inf_g=m_inf, density_g_cm3=column.density_g_cm3, diameter_cm=column.diameter_cm,
                          phi_w_deg=column.phi_w_deg, dimension=column.dimension)
    return Evaluation(m_e, (True,) * len(m_e), m_inf, derived={"k": k})


# --- OSL -----------------------------------------------------------------------------------

def _osl_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    from models.osl import params as osl_params

    if "tau_deg" in given or "psi_deg" in given:
        _exactly(given, ("tau_deg", "psi_deg"), "osl", "eta1, eta2")
        if not {"tau_deg", "psi_deg"} <= set(given):
            raise ValueError("osl: give both tau_deg and psi_deg (or eta1 and eta2)")
        eta1, eta2 = osl_params.eta_from_angles(given["tau_deg"], given["psi_deg"])
    else:
        _exactly(given, ("eta1", "eta2"), "osl", "tau_deg, psi_deg")
        if not {"eta1", "eta2"} <= set(given):
            raise ValueError("osl needs eta1 and eta2 (or tau_deg and psi_deg)")
        eta1, eta2 = given["eta1"], given["eta2"]
    eta1, eta2 = osl_params.require_admissible(eta1, eta2, column.mu_w, column.dimension)
    return {"eta1": eta1, "eta2": eta2}


def _osl_evaluate(params, column, m_t, q, options) -> Evaluation:
    from models.osl import params as osl_params
    from models.osl import solver as osl

    eta1, eta2 = params["eta1"], params["eta2"]
    mu_w = column.mu_w
    unit = osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, column.dimension)
    m_inf = unit * osl_params.m_inf_unit(eta1, eta2, mu_w, column.dimension)
    ell_r = require_non_negative("axis_length_cm", options.axis_length_cm, "cm") / (column.diameter_cm / 2.0)
    if not options.estimates and ell_r == 0.0:  # an optimiser's residuals: the values alone, nothing vouched for
        return _osl_values_only(osl, eta1, eta2, column, m_t, q, m_inf, options.resolution)
    # tension check for each overload down to its deepest point
    loads = sorted({float(v) for v in q if v > 0.0})
    deepest = {v: float(m_t[q == v].max()) for v in loads}
    kwargs = dict(eta1=eta1, eta2=eta2, mu_w=mu_w, dimension=column.dimension, resolution=options.resolution,
                  tolerance=options.tolerance, overloads_over_m_inf=[(v / m_inf, deepest[v] / m_inf) for v in loads],
                  diagnostics=options.diagnostics, estimates=options.estimates)
    from models.osl import tabulated  # the precomputed march first (None where it does not hold the request)

    curve = tabulated.osl_curve(m_t / m_inf, **kwargs) if ell_r == 0.0 and tabulated.answers() else None
    if curve is None:
        curve = osl.osl_curve(m_t / m_inf, axis_length_r=ell_r, **kwargs)
    m_e = m_inf * curve.f0 + q * curve.fq
    loaded = q > 0.0
    converged = curve.f0_converged & (~loaded | curve.fq_converged)
    limit_x = min(curve.f0_converged_to_x, curve.fq_converged_to_x) if loaded.any() else curve.f0_converged_to_x
    tau, psi = osl_params.angles_from_eta(eta1, eta2)
    warnings = list(curve.warnings)
    for t in curve.tension:
        warnings.extend(_tension_warnings(t, m_inf))
    if options.diagnostics and not converged.all():
        warnings.append(f"{int((~converged).sum())} of {converged.size} values not converged to "
                        f"{options.tolerance:g} (see converged flags)")
    derived = {"m_inf_g": m_inf, "k_eff": eta1 / (1.0 - (2.0 / 3.0 if column.dimension == 3 else 0.5) * mu_w * eta2),
               "tau_deg": tau, "psi_deg": psi, "resolution": float(curve.resolution),
               "axis_length_cm": float(options.axis_length_cm),
               "osl_table": float(curve.solver == "table"),  # 1: answered by the precomputed table, 0: marched
               "osl_pure_python": 0.0}  # 1: by the table read in plain Python (_osl_floats), 0: with numpy
    if curve.balance_residual is not None:
        derived["balance_residual"] = curve.balance_residual
    error = m_inf * curve.f0_error + q * curve.fq_error
    x = m_t / m_inf
    in_range = (x <= curve.singular.undefined_from_x) & (~loaded | (x < curve.singular.field_unbounded_from_x))
    in_range &= x <= osl.X_CAP
    return Evaluation(m_e, converged, m_inf, limit_x * m_inf, derived, tuple(warnings), error, in_range)


# When the numpy-free evaluator answers (measured in fresh processes, predict at 22 deg, load 5.6 on 2 cores:
# 3 masses 166 ms against 525 ms on numpy's path, 1024 masses 291 against 668, 4096 571 against 814, 8192 885
# against 708): up to OSL_FLOAT_POINTS points, a third of where it stops being cheaper; and OSL_FLOAT_CALLS calls
# a process (each some tens of ms in plain Python: after about as many as numpy's import and the table's load
# would have cost, a script that keeps asking is cheaper with numpy, which it then loads once).
OSL_FLOAT_POINTS = 2000
OSL_FLOAT_CALLS = 8
_osl_float_calls = 0


def _osl_floats(params, column, m_t, q, options) -> Evaluation | None:
    """OSL on floats for a one-shot prediction (``daq predict``): the table read in plain Python
    (``models.osl.table_floats``), the values, estimates and flags of ``_osl_evaluate`` on the table to
    rounding.  None (``_osl_evaluate`` answers) where it does not hold the request: numpy already loaded
    (its path is then the cheaper), more than ``OSL_FLOAT_POINTS`` points or ``OSL_FLOAT_CALLS`` calls already,
    an overload (its tension check needs the march's field), a 2D column, an axis length, values only or no
    diagnostics (a fit's calls), or
    wherever ``table_floats.curve`` refuses (``derived["osl_pure_python"]`` says which path answered)."""
    import sys

    global _osl_float_calls
    # (table.ENABLED needs no test here: models.osl.table imports numpy, so a process that set it has numpy)
    if ("numpy" in sys.modules or not 0 < len(m_t) <= OSL_FLOAT_POINTS or _osl_float_calls >= OSL_FLOAT_CALLS
            or any(v > 0.0 for v in q) or column.dimension != 3 or options.axis_length_cm != 0.0
            or not options.estimates or not options.diagnostics):
        return None
    from models.osl import params as osl_params
    from models.osl import table_floats

    _osl_float_calls += 1

    eta1, eta2, mu_w = params["eta1"], params["eta2"], column.mu_w
    unit = osl_params.mass_unit_g(column.density_g_cm3, column.diameter_cm, column.dimension)
    m_inf = unit * osl_params.m_inf_unit(eta1, eta2, mu_w, column.dimension)
    xs = [m / m_inf for m in m_t]
    tol = require_in_range("tolerance", options.tolerance, 1e-14, 1.0, open_low=True)
    curve = table_floats.curve(xs, eta1, eta2, mu_w, options.resolution, tol)
    if curve is None:
        return None
    warnings: list[str] = []
    if not all(curve.f0_converged):  # (diagnostics are on: the calls without them took the numpy path)
        warnings.append(f"{sum(not ok for ok in curve.f0_converged)} of {len(xs)} values not converged to "
                        f"{options.tolerance:g} (see converged flags)")
    tau, psi = osl_params.angles_from_eta(eta1, eta2)
    derived = {"m_inf_g": m_inf, "k_eff": eta1 / (1.0 - 2.0 / 3.0 * mu_w * eta2), "tau_deg": tau, "psi_deg": psi,
               "resolution": float(options.resolution), "axis_length_cm": 0.0,
               "osl_table": 1.0, "osl_pure_python": 1.0}  # answered by the table, in plain Python
    in_range = tuple(x <= curve.undefined_from_x and x <= table_floats.X_CAP for x in xs)
    return Evaluation(tuple(m_inf * f for f in curve.f0), curve.f0_converged, m_inf,
                      curve.f0_converged_to_x * m_inf, derived, tuple(warnings),
                      tuple(m_inf * e for e in curve.f0_error), in_range)  # type: ignore[arg-type]


def _osl_values_only(osl, eta1, eta2, column, m_t, q, m_inf, resolution) -> Evaluation:
    """The evaluation of ``Options(estimates=False)`` (the values of a full evaluation bit for bit): no
    error estimates (NaN), nothing flagged converged, no converged range, no diagnostics or warnings
    beyond saying so."""
    import numpy as np  # loaded already: the solver uses it

    from models.osl import tabulated  # the precomputed march first (None where it does not hold the request)

    kwargs = dict(eta1=eta1, eta2=eta2, mu_w=column.mu_w, dimension=column.dimension, resolution=resolution)
    got = tabulated.osl_values(m_t / m_inf, **kwargs) if tabulated.answers() else None  # as a curve would be
    f0, fq = got if got is not None else osl.osl_values(m_t / m_inf, **kwargs)
    none = np.zeros(m_t.size, dtype=bool)
    return Evaluation(m_inf * f0 + q * fq, none, m_inf, 0.0, {"m_inf_g": m_inf, "resolution": float(resolution)},
                      ("values only (estimates=False): no error estimates, nothing flagged converged",),
                      np.full(m_t.size, np.nan), none.copy())


# --- IFE ----------------------------------------------------------------------------------

def _ife_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    from models.ife import slices as ife

    _exactly(given, ("phi_deg", "phi_w_deg"), "ife")
    if "phi_deg" not in given:
        raise ValueError("ife needs phi_deg, the internal friction angle (deg)")
    if column.dimension != 3:
        raise ValueError("ife is implemented for the 3D tube only (dimension=3)")
    phi_w = given.get("phi_w_deg", column.phi_w_deg)
    ife.ife_wall_ratio(given["phi_deg"], phi_w)  # validates both angles
    return {"phi_deg": float(given["phi_deg"]), "phi_w_deg": float(phi_w)}


def _ife_floats(params, column, m_t, q, options) -> Evaluation:
    from models import janssen
    from models.ife import slices as ife

    phi, phi_w = params["phi_deg"], params["phi_w_deg"]
    wall = ife.ife_wall_ratio(phi, phi_w)
    rig = dict(density_g_cm3=column.density_g_cm3, diameter_cm=column.diameter_cm)
    m_inf = ife.ife_m_inf_g(phi_deg=phi, phi_w_deg=phi_w, form="slice", **rig)
    m_e = tuple(janssen.janssen_point_g(m, m_inf, load) for m, load in zip(m_t, q, strict=True))
    warnings: tuple[str, ...] = ()
    if wall.clamped:
        warnings = (f"phi_w = {phi_w:g} deg >= phi = {phi:g} deg: the wall is rougher than the grains, slip is "
                    f"inside the packing; phi_w_eff = {wall.phi_w_effective_deg:g} deg used",)
    derived = {"k_w": wall.k_active, "m_inf_deep_g": ife.ife_m_inf_g(phi_deg=phi, phi_w_deg=phi_w, form="deep", **rig),
               "phi_w_effective_deg": wall.phi_w_effective_deg, "clamped": float(wall.clamped)}
    return Evaluation(m_e, (True,) * len(m_e), m_inf, derived=derived, warnings=warnings)


def _ife_moc_evaluate(params, column, m_t, q, options) -> Evaluation:
    """The full IFE stress field by characteristics (non-linear in Q: one march per overload)."""
    import numpy as np

    from models.ife import moc as ife_moc

    m_e = np.zeros(m_t.size)
    converged = np.zeros(m_t.size, dtype=bool)
    error = np.zeros(m_t.size)
    warnings: list[str] = []
    m_inf = math.nan
    for load in np.unique(q):
        sel = q == load
        res = ife_moc.ife_moc_apparent_mass(m_t[sel], phi_deg=params["phi_deg"], phi_w_deg=params["phi_w_deg"],
                                            density_g_cm3=column.density_g_cm3, diameter_cm=column.diameter_cm,
                                            overload_g=float(load))
        m_e[sel], converged[sel], error[sel] = res.apparent_mass_g, res.converged, res.error_estimate_g
        m_inf = res.m_inf_deep_g
        if res.status != "ok":
            warnings.append(f"Q = {load:g} g: {res.status}: {res.message}")
        if (~res.valid).any():
            warnings.append(f"Q = {load:g} g: {int((~res.valid).sum())} depth(s) not reached by the march "
                            f"(M_e reported as 0, flagged unconverged)")
    valid_to = float(m_t[~converged].min()) if (~converged).any() else math.inf
    return Evaluation(m_e, converged, m_inf, valid_to, {"m_inf_deep_g": m_inf}, tuple(warnings), error,
                      converged.copy())


def _tension_warnings(t: TensionCheck, m_inf: float) -> list[str]:
    q_g = t.overload_over_m_inf * m_inf
    out = []
    if t.bulk_min_sigma_zz is not None and t.bulk_min_sigma_zz < 0.0:
        out.append(f"incompatible load: Q = {q_g:.4g} g puts the column in tension (min sigma_zz = "
                   f"{t.bulk_min_sigma_zz:.3g} rho g R at r = {t.bulk_at_r:.2f} R, M_t = {t.bulk_at_x * m_inf:.4g} g)")
    if t.past_focus:
        out.append(f"incompatible load: with Q = {q_g:.4g} g the column reaches past the first axis focus of the "
                   f"corner front (M_t > {t.checked_to_x * m_inf:.4g} g), where the overload field is unbounded "
                   f"near the axis in this model, so any Q > 0 puts part of it in tension "
                   f"(docs/theory/osl.md, 'Axis focusing'); "
                   f"M_e is still the model's value")
    return out


# --- empirical -----------------------------------------------------------------------------

def _empirical_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    _exactly(given, ("m_inf_g", "m_b_g"), "empirical")
    if not {"m_inf_g", "m_b_g"} <= set(given):
        raise ValueError("empirical needs m_inf_g and m_b_g (g)")
    return {"m_inf_g": require_positive("m_inf_g", given["m_inf_g"], "g"),
            "m_b_g": require_non_negative("m_b_g", given["m_b_g"], "g")}


def _empirical_floats(params, column, m_t, q, options) -> Evaluation:
    from models import empirical

    m_inf, m_b = params["m_inf_g"], params["m_b_g"]
    m_e = tuple(empirical.empirical_point_g(m, m_inf, m_b, load) for m, load in zip(m_t, q, strict=True))
    return Evaluation(m_e, (True,) * len(m_e), empirical.empirical_m_inf_g(m_inf_g=m_inf, m_b_g=m_b))


# --- elastic ------------------------------------------------------------------------------

def _elastic_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    from models.elastic import model as elastic

    _exactly(given, ("nu",), "elastic")
    if "nu" not in given:
        raise ValueError("elastic needs nu, the Poisson ratio, in (0, 0.5)")
    if column.dimension != 3:
        raise ValueError("elastic is implemented for the 3D tube only (dimension=3)")
    return {"nu": elastic.column.require_nu(given["nu"])}


def _elastic_fit_refusal(column: Column) -> str | None:
    from models.elastic import table

    tab = table.load()
    if tab is None:
        return None
    low, high = float(tab.phi_w_deg[0]), float(tab.phi_w_deg[-1])
    if low <= column.phi_w_deg <= high:
        return None
    return (f"elastic is fitted from its table, phi_w_deg in [{low:g}, {high:g}] deg; at phi_w_deg = "
            f"{column.phi_w_deg:g} deg every value is a finite-element solve of seconds (evaluate it with predict)")


def _elastic_evaluate(params, column, m_t, q, options) -> Evaluation:
    import numpy as np

    from models.elastic import model as elastic

    r = elastic.evaluate(params["nu"], mu_w=column.mu_w, density_g_cm3=column.density_g_cm3,
                         diameter_cm=column.diameter_cm, mass_total_g=m_t, overload_g=q, top=options.top,
                         bottom=options.bottom, tolerance=max(options.tolerance, elastic.TOLERANCE),
                         diagnostics=options.diagnostics)
    derived = {**r.derived, "top_piston": float(options.top == "piston"),
               "plate_rough": float(options.bottom == "rough")}
    return Evaluation(r.mass_apparent_g, r.converged, r.m_inf_g, derived=derived, warnings=r.warnings,
                      error_g=r.error_g, in_range=np.ones(m_t.size, dtype=bool))


COULOMB_PARAMS = ("nu", "lower_um", "youngs_modulus_pa")


def _coulomb_normalise(given: Mapping[str, float], column: Column) -> dict[str, float]:
    from models.elastic import model as elastic

    _exactly(given, COULOMB_PARAMS, "elastic_coulomb")
    missing = [n for n in COULOMB_PARAMS if n not in given]
    if missing:
        raise ValueError(f"elastic_coulomb needs {', '.join(missing)} (nu in (0, 0.5); lower_um, the plate's "
                         f"lowering in um; youngs_modulus_pa, the packing's Young's modulus in Pa)")
    if column.dimension != 3:
        raise ValueError("elastic_coulomb is implemented for the 3D tube only (dimension=3)")
    return {"nu": elastic.column.require_nu(given["nu"]),
            "lower_um": require_non_negative("lower_um", given["lower_um"], "um"),
            "youngs_modulus_pa": require_positive("youngs_modulus_pa", given["youngs_modulus_pa"], "Pa")}


def _coulomb_evaluate(params, column, m_t, q, options) -> Evaluation:
    import numpy as np

    from models.elastic import model as elastic

    r = elastic.coulomb_evaluate(params["nu"], params["lower_um"], params["youngs_modulus_pa"], mu_w=column.mu_w,
                                 density_g_cm3=column.density_g_cm3, diameter_cm=column.diameter_cm,
                                 mass_total_g=m_t, overload_g=q, top=options.top, bottom=options.bottom,
                                 tolerance=max(options.tolerance, elastic.COULOMB_TOLERANCE),
                                 diagnostics=options.diagnostics)
    return Evaluation(r.mass_apparent_g, r.converged, r.m_inf_g, derived=r.derived, warnings=r.warnings,
                      error_g=r.error_g, in_range=np.ones(m_t.size, dtype=bool))


def _janssen_spec() -> ModelSpec:
    from models import janssen

    return ModelSpec(
        "janssen", janssen.VERSION,
        "Janssen: M_e = M_inf (1 - exp(-x)) + Q exp(-x), x = M_t/M_inf; K = rho pi D^3/(16 M_inf mu_w)",
        (ParamSpec("m_inf_g", "g", "saturation mass M_inf", (1e-3, 1e6), 50.0),),
        ("m_inf_g",), _on_arrays(_janssen_floats), _janssen_normalise, evaluate_floats=_janssen_floats)


def _osl_spec() -> ModelSpec:
    return ModelSpec(
        "osl", "osl/1",
        "OSL: sigma_rr = eta1 sigma_zz + eta2 sigma_rz (3D: sigma_tt = sigma_rr), solved on its characteristics",
        (ParamSpec("eta1", "", "closure coefficient of sigma_zz (> 0)", (1e-3, 20.0), 0.6),
         ParamSpec("eta2", "", "closure coefficient of sigma_rz (mu_w eta2 < 1)", (-3.0, 3.0), 0.5)),
        ("eta1", "eta2"), _osl_evaluate, _osl_normalise,
        lambda column: {"eta2": (-3.0, min(3.0, (1.0 - 1e-3) / column.mu_w))}, evaluate_floats=_osl_floats)


_IFE_PARAMS = (
    ParamSpec("phi_deg", "deg", "internal friction angle phi (measured: 25 deg for the paper's beads)", (1.0, 89.0),
              25.0),
    ParamSpec("phi_w_deg", "deg", "wall friction angle (default: the rig's measured phi_w)", (1.0, 89.0), None))


def _ife_spec() -> ModelSpec:
    from models.ife import slices as ife

    return ModelSpec(
        "ife", ife.VERSION,
        "IFE (active, incipient failure everywhere), Janssen-slice form with K = K_w(phi, phi_w)",
        _IFE_PARAMS, (), _on_arrays(_ife_floats), _ife_normalise, evaluate_floats=_ife_floats)


def _ife_moc_spec() -> ModelSpec:
    from models.ife import MOC_VERSION

    return ModelSpec(
        "ife_moc", MOC_VERSION,
        "IFE (active) full axisymmetric stress field by the method of characteristics (slow: ~0.2 s)",
        _IFE_PARAMS, (), _ife_moc_evaluate, _ife_normalise)


def _empirical_spec() -> ModelSpec:
    from models import empirical

    return ModelSpec(
        "empirical", empirical.VERSION,
        "Janssen above an unscreened bottom mass M_b (candidate reading of Vanel & Clement 1999)",
        (ParamSpec("m_inf_g", "g", "Janssen saturation mass of the screened part", (1e-3, 1e6), 50.0),
         ParamSpec("m_b_g", "g", "unscreened bottom mass M_b", (0.0, 1e6), 5.0)),
        ("m_inf_g", "m_b_g"), _on_arrays(_empirical_floats), _empirical_normalise,
        evaluate_floats=_empirical_floats)


def _elastic_spec() -> ModelSpec:
    from models.elastic import VERSION

    return ModelSpec(
        "elastic", VERSION,
        "isotropic linear elasticity, rigid wall with friction fully mobilised (sigma_rz = mu_w sigma_rr), "
        "finite elements; M_inf = rho pi D^3 (1 - nu)/(16 mu_w nu), the plate reads M_inf f0(inf) < M_inf",
        (ParamSpec("nu", "", "Poisson ratio, in (0, 0.5) (fits: 0.10-0.46, the tabulated range)", (0.10, 0.46), 0.3),),
        ("nu",), _elastic_evaluate, _elastic_normalise, fit_refusal=_elastic_fit_refusal)


def _coulomb_spec() -> ModelSpec:
    from models.elastic import COULOMB_VERSION

    return ModelSpec(
        "elastic_coulomb", COULOMB_VERSION,
        "isotropic linear elasticity with a Coulomb wall (stick, slip, separation), after lowering the plate "
        "by lower_um from the unmobilised state (slow: seconds per point; evaluated, not fitted)",
        (ParamSpec("nu", "", "Poisson ratio, in (0, 0.5)", (0.01, 0.49), 0.3),
         ParamSpec("lower_um", "um", "how far the plate was lowered", (0.0, 1e6), 30.0),
         ParamSpec("youngs_modulus_pa", "Pa", "the packing's effective Young's modulus", (1e3, 1e11), 1e7)),
        (), _coulomb_evaluate, _coulomb_normalise)


class _Models(Mapping[str, ModelSpec]):
    """The model table: name -> ModelSpec, each made (and its model's module imported) when it is first looked
    up, then kept.  Listing the names, ``in`` and ``len`` make none: ``daq predict --model osl`` loads OSL's
    modules only, not IFE's or the elastic models'."""

    def __init__(self, makers: dict[str, Callable[[], ModelSpec]]) -> None:
        self._makers = makers
        self._made: dict[str, ModelSpec] = {}

    def __getitem__(self, name: str) -> ModelSpec:
        try:
            return self._made[name]
        except KeyError:
            make = self._makers[name]  # KeyError for an unknown name, as a dict's
        return self._made.setdefault(name, make())  # (two threads may both make it: one is kept)

    def __contains__(self, name: object) -> bool:
        return name in self._makers

    def __iter__(self) -> Iterator[str]:
        return iter(self._makers)

    def __len__(self) -> int:
        return len(self._makers)

    def __repr__(self) -> str:
        return f"MODELS({', '.join(self._makers)})"


MODELS: Mapping[str, ModelSpec] = _Models({
    "janssen": _janssen_spec,
    "osl": _osl_spec,
    "ife": _ife_spec,
    "ife_moc": _ife_moc_spec,
    "empirical": _empirical_spec,
    "elastic": _elastic_spec,
    "elastic_coulomb": _coulomb_spec,
})
"""Every model by name (janssen, osl, ife, ife_moc, empirical, elastic, elastic_coulomb): its parameters,
their units and bounds, and how to evaluate it.  ``get_model(name)`` looks one up with a clear error.  A
read-only mapping whose entries are made on first use (``_Models``)."""


def get_model(name: str) -> ModelSpec:
    """Return the ModelSpec called ``name`` or raise ValueError listing the known models."""
    try:
        return MODELS[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(sorted(MODELS))}") from None
