"""How a fit is run: one options object (``FitOptions``) and the numbers that tune the fits.

The data (poured and apparent masses, their dispersion and standard errors) and the column are the
fit's arguments; everything that says *how* to fit them (which parameters are free, where to start,
the bounds, the error floor, the solver's resolution, which intervals to compute) is one
``FitOptions``, so that a caller builds it once and passes it on, and a new option does not add a
keyword to every function on the way.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

DEFAULT_FIT_TOLERANCE = 1e-8
# The linearisation check (intervals.linearity): chi^2 is evaluated at theta_hat +- z along each parameter's
# linearised profile path (theta_j moved by z stderr_j, the others by their regression on it), z = 1 and
# 1.96.  A quadratic chi^2 rises there by exactly z^2 (times the errors' scale); where the rise is off by
# more than this share, or the path leaves the bounds, the linearised interval is not trusted and
# ``auto_profile_levels`` switches that fit to its profile-likelihood intervals.
LINEARITY_TOLERANCE = 0.25
LINEARITY_Z = {"68.3": 1.0, "95": 1.959964}
# A point of the linearisation check or of a profile whose chi^2 is below the fit's minimum by more than
# this shows that the optimiser stopped short of the minimum (OSL's likelihood has more than one valley
# with single fills); the fit restarts from that point, at most MAX_RESTARTS times.
RESTART_CHI2_DROP = 1e-3
MAX_RESTARTS = 3
# The likelihood-ratio calibration (intervals.lr_calibration): replicates of a parametric bootstrap whose
# 2 ln LR law replaces chi2(1) for the profile's thresholds.  59 replicates make the 41st and 57th smallest
# the 68.3 % and 95 % thresholds (41/60, 57/60: exact levels where the law at the optimum is the law at
# the truth); their seed, fixed so that a reply (and its cache entry) does not change between requests.
CALIBRATION_REPLICATES = 59
CALIBRATION_SEED = 0
# The tested intervals (intervals._tested, FitOptions.lr_test_replicates): replicates drawn at each profile end;
# 59 for the same reason as the calibration's (41/60 and 57/60 are 68.3 % and 95 % exactly).
TEST_REPLICATES = 59
JACOBIANS = ("solver", "optimiser")


@dataclass(frozen=True)
class FitOptions:
    """How to fit: free and fixed parameters, starts, bounds, error floor, solver and intervals.

    ``fixed``: values of parameters held; ``free``: the parameters fitted (default: the model's own,
    minus the fixed ones); ``start``, ``bounds``: per parameter, overriding the model's.  ``delta_floor_g``:
    the floor of the Delta_i (default: DELTA_FLOOR_FRACTION of the largest, at least DELTA_FLOOR_MIN_G).
    ``bootstrap``: case-resampling replicates (0: none), drawn with ``seed``.  ``tolerance``: the
    optimiser's x, f and gradient tolerances.  ``axis_length_cm``, ``resolution``, ``top``, ``bottom``: the
    model's own options (see ``predict``).  ``profile_levels``: profile-likelihood intervals at these
    levels, always; ``auto_profile_levels``: at these levels only where the linearisation check fails.
    ``calibration``: replicates of the parametric bootstrap that calibrates the profiles' likelihood-ratio
    thresholds (0: Wilks' chi2(1) quantiles; see intervals.lr_calibration; drawn with ``seed``, or
    CALIBRATION_SEED).  ``lr_test_replicates``: where the linearisation check fails, the profiles' thresholds
    are tested by that many replicates drawn at each interval's end (0: Wilks; intervals._tested;
    TEST_REPLICATES is the service's default).  ``jacobian``: the covariance Jacobian of numerically solved
    models, "solver" (central differences at a resolution where the values are accurate) or "optimiser"
    (least_squares' own, for comparison).
    """

    fixed: Mapping[str, float] | None = None
    free: Sequence[str] | None = None
    start: Mapping[str, float] | None = None
    bounds: Mapping[str, tuple[float, float]] | None = None
    delta_floor_g: float | None = None
    bootstrap: int = 0
    seed: int | None = None
    tolerance: float = DEFAULT_FIT_TOLERANCE
    axis_length_cm: float = 0.0
    resolution: int | None = None
    top: str = "free"
    bottom: str = "frictionless"
    profile_levels: Sequence[float] = ()
    auto_profile_levels: Sequence[float] = ()
    jacobian: str = "solver"
    calibration: int = 0
    lr_test_replicates: int = 0

    def __post_init__(self) -> None:
        """Reject a Jacobian choice that does not exist (the other options are checked where they are used)."""
        if self.jacobian not in JACOBIANS:
            raise ValueError(f"jacobian={self.jacobian!r} must be 'solver' or 'optimiser'")
        for name in ("calibration", "lr_test_replicates"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"{name}={value!r} replicates must be a whole number >= 0")

    def with_settings(self, settings: Mapping[str, Any]) -> FitOptions:
        """These options with some replaced by name (the keywords ``fit_model`` accepts); an unknown name
        raises ValueError naming it and the options that exist."""
        names = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(settings) - names)
        if unknown:
            raise ValueError(f"unknown fit option(s) {', '.join(unknown)}: allowed {', '.join(sorted(names))}")
        return dataclasses.replace(self, **settings) if settings else self
