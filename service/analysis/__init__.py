"""Rows -> numbers -> models -> results: no HTTP and no database here (see ``service.analysis.fits``)."""

from .fits import (
                   PROFILED,
                   Selection,
                   available_models,
                   campaign,
                   clean,
                   compare,
                   curve,
                   curves_of,
                   default_models,
                   ensemble,
                   extrapolation_warning,
                   fit_one,
                   fits,
                   in_tube,
                   numerics,
                   one_tube,
                   parse_models,
                   rig_of,
                   select_runs,
)

__all__ = ["PROFILED", "Selection", "available_models", "campaign", "clean", "compare", "curve", "curves_of",
           "default_models", "ensemble", "extrapolation_warning", "fit_one", "fits", "in_tube", "numerics",
           "one_tube", "parse_models", "rig_of", "select_runs"]
