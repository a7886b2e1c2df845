"""The public names of ``models``, each with the module that defines it: the one list of them.

Type checkers and editors read this stub instead of ``__init__.py``.  At run time ``__init__.py``
reads the same lines to know where to find a name when it is first used (lazy loading, PEP 562),
and takes ``__all__`` from them: a name added here is exported, typed and lazily loaded at once.
Keep to the form ``from .module import name as name`` (ruff sorts the lines): the loader reads only that.
"""

from ._checks import (
    InadmissibleParameters as InadmissibleParameters,
)
from .dispersion import SPARSE_N as SPARSE_N
from .dispersion import DispersionModel as DispersionModel
from .dispersion import fit_dispersion as fit_dispersion
from .dispersion import point_errors as point_errors
from .empirical import empirical_apparent_mass_g as empirical_apparent_mass_g
from .empirical import empirical_m_inf_g as empirical_m_inf_g
from .ensemble import Ensemble as Ensemble
from .ensemble import EnsemblePoint as EnsemblePoint
from .ensemble import RunCurve as RunCurve
from .ensemble import build_ensemble as build_ensemble
from .ensemble import value_at_density as value_at_density
from .fitting import FitOptions as FitOptions
from .fitting import FitResult as FitResult
from .fitting import compare_fits as compare_fits
from .fitting import fit_model as fit_model
from .janssen import janssen_apparent_mass_g as janssen_apparent_mass_g
from .janssen import janssen_f0 as janssen_f0
from .janssen import janssen_fq as janssen_fq
from .janssen import janssen_k as janssen_k
from .janssen import janssen_m_inf_g as janssen_m_inf_g
from .janssen import wall_friction as wall_friction
from .osl.exact2d import (
    osl2d_exact_f as osl2d_exact_f,
)
from .osl.params import angles_from_eta as angles_from_eta
from .osl.params import eta_from_angles as eta_from_angles
from .osl.params import osl_m_inf_g as osl_m_inf_g
from .osl.solver import OslCurve as OslCurve
from .osl.solver import OslField as OslField
from .osl.solver import TensionCheck as TensionCheck
from .osl.solver import osl_curve as osl_curve
from .osl.solver import osl_field as osl_field
from .osl.validity import OslValidity as OslValidity
from .osl.validity import osl_validity as osl_validity
from .overload import Overshoot as Overshoot
from .overload import collapse as collapse
from .overload import overshoot as overshoot
from .prediction import Prediction as Prediction
from .prediction import predict as predict
from .registry import MODELS as MODELS
from .registry import Column as Column
from .registry import ModelSpec as ModelSpec
from .registry import ParamSpec as ParamSpec
from .registry import get_model as get_model
from .spacing import (
    sqrt_spaced_masses_g as sqrt_spaced_masses_g,
)
from .table1 import TABLE1 as TABLE1
from .table1 import Table1Row as Table1Row
from .table1 import janssen_k_at as janssen_k_at
from .table1 import osl_parameters_at as osl_parameters_at
