"""Input validation for the models package: the wording of every ValueError lives here.

Messages always name the parameter, the offending value, the allowed range and the unit,
so that a CLI or an HTTP layer can show them unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray


class InadmissibleParameters(ValueError):
    """Parameters outside the model's admissible domain (e.g. tension, ill-posed closure)."""


def require_finite(name: str, value: float, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ValueError if it is not a finite number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a number{_unit(unit)}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}={value!r} must be a finite number{_unit(unit)}")
    return v


def require_positive(name: str, value: float, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ValueError unless it is finite and > 0."""
    v = require_finite(name, value, unit)
    if v <= 0.0:
        raise ValueError(f"{name}={v:g}{_unit(unit)} must be > 0")
    return v


def require_non_negative(name: str, value: float, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ValueError unless it is finite and >= 0."""
    v = require_finite(name, value, unit)
    if v < 0.0:
        raise ValueError(f"{name}={v:g}{_unit(unit)} must be >= 0")
    return v


def require_in_range(
    name: str, value: float, low: float, high: float, unit: str = "", *, open_low: bool = False,
    open_high: bool = False,
) -> float:
    """Return ``value`` as a float, or raise ValueError unless it lies in the given interval."""
    v = require_finite(name, value, unit)
    bad_low = v <= low if open_low else v < low
    bad_high = v >= high if open_high else v > high
    if bad_low or bad_high:
        lo, hi = ("(" if open_low else "["), (")" if open_high else "]")
        raise ValueError(f"{name}={v:g}{_unit(unit)} is outside {lo}{low:g}, {high:g}{hi}{_unit(unit)}")
    return v


def as_finite_array(name: str, values: ArrayLike, unit: str = "", *, non_negative: bool = False) -> NDArray[np.float64]:
    """Return ``values`` as a 1-D float array, or raise ValueError naming the first bad entry."""
    try:
        arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numbers{_unit(unit)}, got {values!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D sequence, got shape {arr.shape}")
    bad = ~np.isfinite(arr)
    if non_negative:
        bad |= arr < 0.0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        need = "finite and >= 0" if non_negative else "finite"
        raise ValueError(f"{name}[{i}]={float(arr[i])!r}{_unit(unit)} must be {need}")
    return arr


def _unit(unit: str) -> str:
    return f" {unit}" if unit else ""
