"""``predict``: any model's apparent mass M_e(M_t, Q) in grams, with per-point validity.

This is the one entry point the simulator, ``daq predict`` and the service use to evaluate a
model.  Masses are in g (g per cm of slab in 2D), density in g/cm3, lengths in cm, angles in deg.
With parameters fitted at Q = 0, predictions for any Q follow by linear superposition (exact for
Janssen, OSL and the empirical model).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

from ._checks import as_finite_array, as_finite_floats
from ._frozen import Frozen
from .registry import Column, Options, get_model

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

ERROR_REPORTING = ("elastic", "elastic_coulomb")  # models whose points carry error_g in the JSON (others unchanged)


def _array(values: ArrayLike, dtype: Any = float) -> Any:
    import numpy as np

    return np.asarray(values, dtype=dtype)


class Prediction(Frozen):
    """A model's M_e at the requested (M_t, Q), with flags saying where it can be trusted.

    The per-point values are numpy arrays to the reader.  A closed-form model's are computed on
    floats and kept as tuples, turned into arrays when read: ``to_dict`` (``daq predict
    --json``) then never loads numpy.  A frozen record (``models._frozen``: no dataclass, whose module
    costs a one-shot prediction its import); ``repr`` leaves the per-point fields out.
    """

    _fields = ("model", "version", "params", "m_inf_g", "points_mass_total_g", "points_overload_g",
               "points_mass_apparent_g", "points_converged", "valid_up_to_mass_total_g", "derived", "warnings",
               "axis_length_cm", "points_error_g")
    _shown = ("model", "version", "params", "m_inf_g", "valid_up_to_mass_total_g", "derived", "warnings",
              "axis_length_cm")
    model: str
    version: str
    params: dict[str, float]
    m_inf_g: float
    # tuples from a closed form, arrays from a solver (see above)
    points_mass_total_g: NDArray[np.float64] | Sequence[float]
    points_overload_g: NDArray[np.float64] | Sequence[float]
    points_mass_apparent_g: NDArray[np.float64] | Sequence[float]
    points_converged: NDArray[np.bool_] | Sequence[bool]
    valid_up_to_mass_total_g: float
    derived: dict[str, float]
    warnings: tuple[str, ...]
    axis_length_cm: float
    points_error_g: NDArray[np.float64] | Sequence[float] | None  # estimated numerical error, if any

    def __init__(self, model: str, version: str, params: dict[str, float], m_inf_g: float,
                 points_mass_total_g: NDArray[np.float64] | Sequence[float],
                 points_overload_g: NDArray[np.float64] | Sequence[float],
                 points_mass_apparent_g: NDArray[np.float64] | Sequence[float],
                 points_converged: NDArray[np.bool_] | Sequence[bool], valid_up_to_mass_total_g: float,
                 derived: dict[str, float] | None = None, warnings: tuple[str, ...] = (), axis_length_cm: float = 0.0,
                 points_error_g: NDArray[np.float64] | Sequence[float] | None = None) -> None:
        self._set(model=model, version=version, params=params, m_inf_g=m_inf_g,
                  points_mass_total_g=points_mass_total_g, points_overload_g=points_overload_g,
                  points_mass_apparent_g=points_mass_apparent_g, points_converged=points_converged,
                  valid_up_to_mass_total_g=valid_up_to_mass_total_g, derived={} if derived is None else derived,
                  warnings=warnings, axis_length_cm=axis_length_cm, points_error_g=points_error_g)

    @property
    def mass_total_g(self) -> NDArray[np.float64]:
        """Poured masses M_t (g), as asked."""
        return _array(self.points_mass_total_g)

    @property
    def overload_g(self) -> NDArray[np.float64]:
        """Overload Q (g) at each point."""
        return _array(self.points_overload_g)

    @property
    def mass_apparent_g(self) -> NDArray[np.float64]:
        """Apparent mass M_e (g) the plate carries at each point."""
        return _array(self.points_mass_apparent_g)

    @property
    def converged(self) -> NDArray[np.bool_]:
        """True where the value is trustworthy (the solver converged, inside the model's validity)."""
        return _array(self.points_converged, bool)

    @property
    def error_g(self) -> NDArray[np.float64] | None:
        """Estimated numerical error of each value, where the model gives one (elastic models), else None."""
        return None if self.points_error_g is None else _array(self.points_error_g)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able dict (infinities as None); points carry ``error_g`` where the model estimates it."""
        points: list[dict[str, float | bool | None]] = [
            {"mass_total_g": float(mt), "overload_g": float(q), "mass_apparent_g": float(me), "converged": bool(ok)}
            for mt, q, me, ok in zip(self.points_mass_total_g, self.points_overload_g, self.points_mass_apparent_g,
                                     self.points_converged)
        ]
        if self.points_error_g is not None:
            for point, err in zip(points, self.points_error_g):
                point["error_g"] = float(err) if math.isfinite(err) else None
        return {
            "model": self.model,
            "version": self.version,
            "params": dict(self.params),
            "m_inf_g": self.m_inf_g,
            "valid_up_to_mass_total_g": None if math.isinf(self.valid_up_to_mass_total_g)
            else self.valid_up_to_mass_total_g,
            "axis_length_cm": self.axis_length_cm,
            "derived": dict(self.derived),
            "points": points,
            "warnings": list(self.warnings),
        }


def _overload_message(given: int, size: int) -> str:
    return f"overload_g has {given} values for {size} masses; give one value or one per mass"


def broadcast_overload(overload_g: ArrayLike, size: int) -> NDArray[np.float64]:
    """Return the overloads as an array of ``size`` (a scalar applies to every point)."""
    import numpy as np

    q = as_finite_array("overload_g", overload_g, "g", non_negative=True)
    if q.size == 1:
        return np.full(size, q[0])
    if q.size != size:
        raise ValueError(_overload_message(q.size, size))
    return q


def _broadcast_overload_floats(overload_g: ArrayLike, size: int) -> tuple[float, ...]:
    """``broadcast_overload`` on floats (no numpy)."""
    q = as_finite_floats("overload_g", overload_g, "g", non_negative=True)
    if len(q) == 1:
        return q * size
    if len(q) != size:
        raise ValueError(_overload_message(len(q), size))
    return q


def predict(
    model: str,
    params: Mapping[str, float],
    *,
    mass_total_g: ArrayLike,
    overload_g: ArrayLike = 0.0,
    density_g_cm3: float,
    diameter_cm: float,
    phi_w_deg: float,
    dimension: int = 3,
    axis_length_cm: float = 0.0,
    resolution: int | None = None,
    tolerance: float | None = None,
    top: str = "free",
    bottom: str = "frictionless",
) -> Prediction:
    """Return model ``model``'s apparent masses for the given poured masses and overloads.

    Raises ValueError for bad input (the message names the value, the range and the unit) and
    ``InadmissibleParameters`` (a ValueError) for parameters outside the model's domain, e.g.
    OSL with mu_w eta2 >= 1 (tension at the wall).  ``top`` ('free' or 'piston') and ``bottom``
    ('frictionless' or 'rough') choose the elastic models' boundary conditions.
    """
    spec = get_model(model)
    column = Column(density_g_cm3, diameter_cm, phi_w_deg, dimension)
    canonical = spec.normalise(dict(params), column)
    options = Options(axis_length_cm=axis_length_cm,
                      resolution=resolution or 2 * Options.resolution,
                      tolerance=tolerance or Options.tolerance, top=top, bottom=bottom)
    ev = None
    if spec.evaluate_floats is not None:  # a closed form (or OSL's table): floats in and out, no numpy
        m_t_floats = as_finite_floats("mass_total_g", mass_total_g, "g", non_negative=True)
        q_floats = _broadcast_overload_floats(overload_g, len(m_t_floats))
        ev = spec.evaluate_floats(canonical, column, m_t_floats, q_floats, options)  # None: not on floats
        m_t: NDArray[np.float64] | Sequence[float] = m_t_floats
        q: NDArray[np.float64] | Sequence[float] = q_floats
    if ev is None:
        m_t_array = as_finite_array("mass_total_g", mass_total_g, "g", non_negative=True)
        q_array = broadcast_overload(overload_g, len(m_t_array))
        ev = spec.evaluate(canonical, column, m_t_array, q_array, options)
        m_t, q = m_t_array, q_array
    return Prediction(
        model=spec.name, version=spec.version, params=canonical, m_inf_g=float(ev.m_inf_g), points_mass_total_g=m_t,
        points_overload_g=q, points_mass_apparent_g=ev.mass_apparent_g, points_converged=ev.converged,
        valid_up_to_mass_total_g=float(ev.valid_up_to_mass_total_g), derived=dict(ev.derived),
        warnings=ev.warnings, axis_length_cm=float(axis_length_cm),
        points_error_g=ev.error_g if spec.name in ERROR_REPORTING else None,
    )
