"""The acquisition plan: *what* one fill does, validated before anything moves.

A ``FillPlan`` is a frozen value: poured mass, overload, taps and lowering per step, number
of steps, the rig's safety limits, the relaxation criterion and the fill's metadata.  Every
value is checked in ``__post_init__``; a bad one raises ``PlanError`` (a ``ValueError``)
naming the value, the allowed range and the unit, and a lowering beyond the rig's per-move
or total-travel limit raises ``SafetyLimitError`` naming the limit.  The procedure
(``daq/procedure/fill.py``) is the *how*.  The ranges of the values a run records are the
record's own (``daq.store.record``): the service refuses an upload with the same ranges and words.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from daq.errors import PlanError, SafetyLimitError
from daq.store.plausibility import MASS_TOLERANCE_G
from daq.store.record import RIG, RUN, FillMetadata, Limit, limit_of

__all__ = ["STEPS", "TAPS", "TAPS_MAX", "FillMetadata", "FillPlan", "RelaxCriterion", "RigLimits"]

TAPS_MAX = 200  # TAPR/1 accepts TAP 1..200
# What the procedure asks for is narrower than what a run may record: the tapper's own range,
# and a lowering that moves (the record also holds uploaded runs with 0 um steps).
TAPS = limit_of(RUN, "taps_per_step").narrowed(low=1, high=TAPS_MAX)
STEPS = limit_of(RUN, "steps_planned")
LOWER = limit_of(RUN, "lower_um").narrowed(low_open=True)


def _check(name: str, value: float, low: float, high: float, unit: str, *, low_open: bool = False) -> None:
    """Raise PlanError unless ``low <= value <= high`` (``low < value`` with ``low_open``).

    For the procedure's own settings (relaxation, tolerances), which the run record does not bound.
    """
    Limit(low, high, unit, low_open=low_open).check(name, value)


@dataclass(frozen=True)
class RigLimits:
    """Safety limits of a rig's stage, checked before any motion.

    ``max_move_um`` bounds one lowering; ``max_travel_um`` bounds the total lowering of
    one fill (the procedure stops, completed, when the next step would exceed it).
    """

    max_move_um: float = 200.0
    max_travel_um: float = 3000.0

    def __post_init__(self) -> None:
        limit_of(RIG, "max_move_um").check("max_move_um", self.max_move_um)
        limit_of(RIG, "max_travel_um").check("max_travel_um", self.max_travel_um)


@dataclass(frozen=True)
class RelaxCriterion:
    """When the apparent mass counts as relaxed after a lowering (see ``daq/procedure/relax.py``).

    Relaxed when, over the last ``window_s`` seconds of readings taken every
    ``sample_period_s``, the least-squares drift (slope x window) is at most
    ``tolerance_g`` and at least ``min_wait_s`` has passed since the move ended; a step
    that is not relaxed after ``timeout_s`` is recorded with ``relaxed = False``.
    """

    window_s: float = 2.0
    tolerance_g: float = 0.01  # leaves ~ tolerance x tau / window above the asymptote (daq/procedure/relax.py)
    timeout_s: float = 60.0
    sample_period_s: float = 0.5
    min_wait_s: float = 0.5

    def __post_init__(self) -> None:
        _check("sample_period_s", self.sample_period_s, 0.01, 10.0, "s")
        _check("window_s", self.window_s, 2 * self.sample_period_s, 600.0, "s")
        _check("tolerance_g", self.tolerance_g, 0.0, 100.0, "g", low_open=True)
        _check("timeout_s", self.timeout_s, self.window_s, 3600.0, "s")
        _check("min_wait_s", self.min_wait_s, 0.0, self.timeout_s, "s")


@dataclass(frozen=True)
class FillPlan:
    """One fill: pour ``mass_total_g`` (+ overload), then ``steps`` x (tap, measure, lower, relax).

    Parameters
    ----------
    mass_total_g : float
        Poured mass M_t, g.
    overload_g : float
        Overload piston mass Q, g (0 = none).
    taps_per_step : int
        Taps before each height reading (1..200).
    tap_schedule : tuple of int
        Taps before each step's height reading, one entry per step (each 1..200); when given it
        replaces ``taps_per_step`` and sets ``steps`` to its length.  Compaction is fastest at the
        first taps (a logarithmic law), so a growing schedule such as (1, 1, 2, 4, 8, 16) sweeps the
        density range evenly.
    lower_um : float
        Lowering of the bottom plate per step, um (a whole number; at most the rig's
        ``max_move_um``).
    steps : int
        Maximum number of steps K.
    diameter_cm : float
        Tube diameter D, cm (density = M_t / (pi (D/2)^2 H)).
    limits, relax, metadata
        See ``RigLimits``, ``RelaxCriterion``, ``FillMetadata``.
    density_plateau_g_cm3 : float
        Stop (completed) when the density's least-squares rise over the last
        ``plateau_steps`` steps is, within two standard errors, below this
        (``daq.procedure.relax.density_has_plateaued``); 0 disables the criterion.
    return_to_start : bool
        Move the plate back to where the fill started once the fill has completed.
    bare_tolerance_g : float
        The emptied plate must read within +-this (g) of the balance's zero before it is zeroed
        again: the zero drifts by well under a gram between fills, and more means a load (a plate
        that still carries beads is never zeroed).
    mass_tolerance_g : float
        Slack (g) of the plausibility window: every relaxed M_e must lie in
        [-mass_tolerance_g, M_t + Q + mass_tolerance_g] (the plate cannot carry more than
        what was poured on it, nor pull); so must the first reading after the pour.  The rule, and
        the bulk density's ceiling from the grains' density, are ``daq.store.plausibility``'s,
        which the service applies to uploads.
    pour_timeout_s : float
        Longest wait (s) for the poured fill to show on the balance after the operator said it
        was ready (with ``--yes``: after daq asked for the pour).
    """

    mass_total_g: float
    overload_g: float = 0.0
    taps_per_step: int = 5
    tap_schedule: tuple[int, ...] = ()
    lower_um: float = 30.0
    steps: int = 10
    diameter_cm: float = 3.8
    limits: RigLimits = field(default_factory=RigLimits)
    relax: RelaxCriterion = field(default_factory=RelaxCriterion)
    metadata: FillMetadata = field(default_factory=FillMetadata)
    density_plateau_g_cm3: float = 0.0005
    plateau_steps: int = 4
    return_to_start: bool = True
    bare_tolerance_g: float = 2.0
    mass_tolerance_g: float = MASS_TOLERANCE_G
    pour_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("mass_total_g", "overload_g", "diameter_cm"):
            limit_of(RUN, name).check(name, getattr(self, name))
        TAPS.check("taps_per_step", self.taps_per_step)
        for k, taps in enumerate(self.tap_schedule):
            TAPS.check(f"tap_schedule[{k}]", taps)
        if self.tap_schedule:
            object.__setattr__(self, "tap_schedule", tuple(int(t) for t in self.tap_schedule))
            object.__setattr__(self, "steps", len(self.tap_schedule))
        STEPS.check("steps", self.steps)
        _check_int("plateau_steps", self.plateau_steps, 2, 100, "steps")
        _check("density_plateau_g_cm3", self.density_plateau_g_cm3, 0.0, 1.0, "g/cm3")
        _check("bare_tolerance_g", self.bare_tolerance_g, 0.0, 100.0, "g", low_open=True)
        _check("mass_tolerance_g", self.mass_tolerance_g, 0.0, 100.0, "g", low_open=True)
        _check("pour_timeout_s", self.pour_timeout_s, 0.0, 86400.0, "s", low_open=True)
        self._check_lowering()

    def _check_lowering(self) -> None:
        LOWER.check("lower_um", self.lower_um)
        if self.lower_um != round(self.lower_um):
            raise PlanError(f"lower_um={self.lower_um!r} is not a whole number of um (the stage resolution is 1 um)")
        for limit_name, limit in (("per-move", self.limits.max_move_um), ("total-travel", self.limits.max_travel_um)):
            if self.lower_um > limit:
                raise SafetyLimitError(f"lowering of {self.lower_um:g} um per step exceeds the rig's {limit_name} "
                                       f"limit of {limit:g} um")

    def taps_for_step(self, k: int) -> int:
        """Return the taps planned before step ``k`` (0-based)."""
        return self.tap_schedule[k] if self.tap_schedule else self.taps_per_step

    def to_dict(self) -> dict[str, object]:
        """Return the plan as plain JSON-able values (stored in the run's ``config_json``)."""
        return asdict(self)


def _check_int(name: str, value: int, low: int, high: int, unit: str) -> None:
    Limit(low, high, unit, integer=True).check(name, value)
