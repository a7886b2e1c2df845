"""Pure numerical physics of the granular column: Janssen, OSL, IFE, empirical; fits.

No I/O, no clocks: every function maps numbers to numbers (see README "Models").
"""

from ._checks import InadmissibleParameters
from .empirical import empirical_apparent_mass_g, empirical_m_inf_g
from .janssen import (
    janssen_apparent_mass_g,
    janssen_f0,
    janssen_fq,
    janssen_k,
    janssen_m_inf_g,
    wall_friction,
)
from .table1 import TABLE1, Table1Row, janssen_k_at, osl_parameters_at

__all__ = [
    "TABLE1",
    "InadmissibleParameters",
    "Table1Row",
    "empirical_apparent_mass_g",
    "empirical_m_inf_g",
    "janssen_apparent_mass_g",
    "janssen_f0",
    "janssen_fq",
    "janssen_k",
    "janssen_k_at",
    "janssen_m_inf_g",
    "osl_parameters_at",
    "wall_friction",
]
