"""Pure numerical physics of the granular column: Janssen, OSL, IFE, empirical; fits.

No I/O, no clocks: every function maps numbers to numbers (docs/theory/).  The uniform
entry points are ``predict`` (any model's M_e with validity flags), ``fit_model`` (the paper's E
criterion), ``build_ensemble`` (averages at a target density) and ``overshoot`` / ``collapse``.

Names are loaded on first use (PEP 562): ``import models`` is cheap, and ``models.predict`` for a
closed-form model never loads the compiled solvers (numba) or the fitter (scipy.optimize).
"""

from __future__ import annotations

import importlib
import importlib.util
from typing import TYPE_CHECKING, Any

_WHERE = {  # public name -> the module that defines it
    "InadmissibleParameters": "models._checks",
    "SPARSE_N": "models.dispersion",
    "DispersionModel": "models.dispersion",
    "fit_dispersion": "models.dispersion",
    "point_errors": "models.dispersion",
    "empirical_apparent_mass_g": "models.empirical",
    "empirical_m_inf_g": "models.empirical",
    "Ensemble": "models.ensemble",
    "EnsemblePoint": "models.ensemble",
    "RunCurve": "models.ensemble",
    "build_ensemble": "models.ensemble",
    "value_at_density": "models.ensemble",
    "FitOptions": "models.fitting",
    "FitResult": "models.fitting",
    "compare_fits": "models.fitting",
    "fit_model": "models.fitting",
    "janssen_apparent_mass_g": "models.janssen",
    "janssen_f0": "models.janssen",
    "janssen_fq": "models.janssen",
    "janssen_k": "models.janssen",
    "janssen_m_inf_g": "models.janssen",
    "wall_friction": "models.janssen",
    "osl2d_exact_f": "models.osl.exact2d",
    "angles_from_eta": "models.osl.params",
    "eta_from_angles": "models.osl.params",
    "osl_m_inf_g": "models.osl.params",
    "OslCurve": "models.osl.solver",
    "OslField": "models.osl.solver",
    "TensionCheck": "models.osl.solver",
    "osl_curve": "models.osl.solver",
    "osl_field": "models.osl.solver",
    "OslValidity": "models.osl.validity",
    "osl_validity": "models.osl.validity",
    "Overshoot": "models.overload",
    "collapse": "models.overload",
    "overshoot": "models.overload",
    "sqrt_spaced_masses_g": "models.spacing",
    "Column": "models.registry",
    "MODELS": "models.registry",
    "ModelSpec": "models.registry",
    "ParamSpec": "models.registry",
    "get_model": "models.registry",
    "TABLE1": "models.table1",
    "Table1Row": "models.table1",
    "janssen_k_at": "models.table1",
    "osl_parameters_at": "models.table1",
}

# ``predict`` names both a submodule and its function: bound here, once, so that importing the
# submodule from elsewhere (``from models.predict import ...``) cannot leave ``models.predict`` a module.
from models.predict import Prediction, predict  # noqa: E402  (cheap: loads no compiled solver)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:  # a submodule used as an attribute (models.table1), as eager imports allowed
        if importlib.util.find_spec(f"models.{name}") is None:
            raise AttributeError(f"module 'models' has no attribute {name!r}")
        return importlib.import_module(f"models.{name}")  # the import binds it here too
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value  # once loaded, a plain attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


if TYPE_CHECKING:  # for type checkers and editors: the same names, imported eagerly
    from models.osl.exact2d import osl2d_exact_f
    from models.osl.params import angles_from_eta, eta_from_angles, osl_m_inf_g
    from models.osl.solver import OslCurve, OslField, TensionCheck, osl_curve, osl_field
    from models.osl.validity import OslValidity, osl_validity

    from ._checks import InadmissibleParameters
    from .dispersion import SPARSE_N, DispersionModel, fit_dispersion, point_errors
    from .empirical import empirical_apparent_mass_g, empirical_m_inf_g
    from .ensemble import Ensemble, EnsemblePoint, RunCurve, build_ensemble, value_at_density
    from .fitting import FitOptions, FitResult, compare_fits, fit_model
    from .janssen import (
        janssen_apparent_mass_g,
        janssen_f0,
        janssen_fq,
        janssen_k,
        janssen_m_inf_g,
        wall_friction,
    )
    from .overload import Overshoot, collapse, overshoot
    from .predict import Prediction, predict
    from .registry import MODELS, Column, ModelSpec, ParamSpec, get_model
    from .spacing import sqrt_spaced_masses_g
    from .table1 import TABLE1, Table1Row, janssen_k_at, osl_parameters_at

__all__ = [
    "MODELS",
    "SPARSE_N",
    "TABLE1",
    "Column",
    "DispersionModel",
    "Ensemble",
    "EnsemblePoint",
    "FitOptions",
    "FitResult",
    "InadmissibleParameters",
    "ModelSpec",
    "OslCurve",
    "OslField",
    "OslValidity",
    "Overshoot",
    "ParamSpec",
    "Prediction",
    "RunCurve",
    "Table1Row",
    "TensionCheck",
    "angles_from_eta",
    "build_ensemble",
    "collapse",
    "compare_fits",
    "empirical_apparent_mass_g",
    "empirical_m_inf_g",
    "eta_from_angles",
    "fit_dispersion",
    "fit_model",
    "get_model",
    "janssen_apparent_mass_g",
    "janssen_f0",
    "janssen_fq",
    "janssen_k",
    "janssen_k_at",
    "janssen_m_inf_g",
    "osl2d_exact_f",
    "osl_curve",
    "osl_field",
    "osl_m_inf_g",
    "osl_parameters_at",
    "osl_validity",
    "overshoot",
    "point_errors",
    "predict",
    "sqrt_spaced_masses_g",
    "value_at_density",
    "wall_friction",
]
