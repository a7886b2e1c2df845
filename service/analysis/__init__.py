"""Rows -> numbers -> models -> typed results.  No HTTP and no database here.

Every numerical step is done by ``models``; this package selects the runs, passes the rig
constants and builds the results, whose types are the wire's (``service.schemas.results``):

* ``selection``: ``Selection`` (rho*, Q, tolerances, tube), the tube filter, the rig constants;
* ``ensemble``: the averaged points and the errors the fits weigh with -> ``EnsembleRead``;
* ``fits``: each model's fit and their comparison -> ``FitsRead``;
* ``predictions``: the Q = 0 fits' predictions at an overload -> ``PredictionsRead``;
* ``campaign``: what the store holds -> ``CampaignRead``;
* ``planning``: the next fills to make (``GET /plan``, ``daq plan``).
"""

from .campaign import campaign, suggest_density
from .clean import clean
from .ensemble import curves_of, ensemble
from .fits import (
    INTERVALS,
    PROFILED,
    available_models,
    compare,
    curve,
    default_models,
    extrapolation_warning,
    fit_one,
    fits,
    fitted_params,
    parse_models,
)
from .selection import Rig, Selection, in_tube, one_tube, rig_of, select_runs, tubes

__all__ = ["INTERVALS", "PROFILED", "Rig", "Selection", "available_models", "campaign", "clean", "compare", "curve",
           "curves_of", "default_models", "ensemble", "extrapolation_warning", "fit_one", "fits", "fitted_params",
           "in_tube", "one_tube", "parse_models", "rig_of", "select_runs", "suggest_density", "tubes"]
