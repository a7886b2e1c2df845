"""The analysis results as the cache holds them: one key per result, computed once per generation.

The routes (``service.http.routes``), the plots and ``/health`` ask here, never ``service.analysis``
directly, so that a result asked for by two of them is computed once.  Each value is the typed
result of ``service.analysis`` (``CampaignRead``, ``EnsembleRead``, ``FitsRead``, ``PredictionsRead``).
"""

from __future__ import annotations

import dataclasses

from . import analysis
from .analysis import predictions as overload
from .cache import AnalysisCache
from .schemas.results import CampaignRead, EnsembleRead, FitsRead, PredictionsRead


def campaign_key(diameter_cm: float | None = None, rig: str | None = None) -> tuple:
    """The cache key of the campaign summary of one tube's runs (the unfiltered one stays ``("campaign",)``)."""
    return ("campaign",) if diameter_cm is None and rig is None else ("campaign", diameter_cm, rig)


def campaign_of(cache: AnalysisCache, diameter_cm: float | None = None, rig: str | None = None) -> CampaignRead:
    """The cached campaign summary (``analysis.campaign``) of the runs from this tube and rig (default: all)."""
    return cache.get(campaign_key(diameter_cm, rig),
                     lambda c: analysis.campaign(analysis.in_tube(c.runs(), diameter_cm, rig)))


def ensemble_of(cache: AnalysisCache, sel: analysis.Selection) -> EnsembleRead:
    """The cached ensemble (``analysis.ensemble``) for this selection."""
    return cache.get(("ensemble", sel), lambda c: analysis.ensemble(c.runs(), sel))


def fits_key(sel: analysis.Selection, names: tuple[str, ...], intervals: str = "auto") -> tuple:
    """The cache key of a /fits answer; the default (auto) one is shared with the plots."""
    return ("fits", sel, names) if intervals == "auto" else ("fits", sel, names, intervals)


def fits_of(cache: AnalysisCache, sel: analysis.Selection, names: tuple[str, ...],
            intervals: str = "auto") -> FitsRead:
    """The cached fits (``analysis.fits``) of the models ``names`` for this selection, with ``intervals``."""
    return cache.get(fits_key(sel, names, intervals), lambda c: analysis.fits(c.runs(), sel, names, intervals))


def predictions_key(sel: analysis.Selection, names: tuple[str, ...], masses: tuple[float, ...]) -> tuple:
    """The cache key of a /predictions answer."""
    return ("predictions", sel, names, masses)


def predictions_of(cache: AnalysisCache, sel: analysis.Selection, names: tuple[str, ...],
                   masses: tuple[float, ...]) -> PredictionsRead:
    """The cached predictions of the fitted models at ``masses`` (g) for this selection's overload."""
    q0 = dataclasses.replace(sel, overload_g=0.0)
    return cache.get(predictions_key(sel, names, masses), lambda c: overload.predictions(
        fits_of(c, q0, names), ensemble_of(c, sel), masses, sel.overload_g))
