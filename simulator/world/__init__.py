"""The physical world of one rig: the column on the plate, the stage under it, the plate load.

The balance asks :meth:`World.plate_load_g` at any time (past readings included, for its
stability window); the tapper calls :meth:`World.tap`; the stepper reports physical motion
with :meth:`World.start_move`; the operator calls :meth:`World.pour`. The load on the plate is a
piecewise history of segments, each relaxing from where the load was to a target:

* target = truth (from :mod:`simulator.world.truth`) + packing deviation (effect ``packing_noise``)
  + the unmobilised excess left by pouring or tapping, minus what lowering has mobilised
  (effect ``mobilisation``; spring of the balance plate included);
* the approach is immediate, or exponential with ``relaxation.tau_s``;
* sudden jumps ring down (``settling``) and taps shake the plate (``tap_vibration``).

With no effect on, the plate carries exactly the truth at the current density at all times.
Units: masses g, lengths mm (stage) and um (lowering), density g/cm3, time s.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Callable
from dataclasses import dataclass

from ..scenes import CompactionSpec, Scene
from ..scenes.effects import packing_sd_g, settling_g, vibration_g
from .clock import SimClock, Timer
from .streams import RandomStreams
from .truth import TruthModel

G_M_S2 = 9.80665
HISTORY_S = 120.0  # how far back plate loads stay answerable (balance windows are shorter)
STAGE_OVERTRAVEL_MM = 2.0  # mechanical ends beyond the home switch and the soft travel


@dataclass
class _Segment:
    """The plate load from ``t0_s`` on: relaxes from ``start_g`` to ``target_g`` (tau 0 = jump)."""

    t0_s: float
    start_g: float
    target_g: float
    tau_s: float

    def value(self, t_s: float) -> float:
        if self.tau_s <= 0.0 or t_s <= self.t0_s:
            return self.target_g if self.tau_s <= 0.0 else self.start_g
        return self.target_g + (self.start_g - self.target_g) * math.exp(-(t_s - self.t0_s) / self.tau_s)


@dataclass
class Column:
    """The grains in the tube: what was poured and what taps and lowering did to it."""

    mass_total_g: float
    overload_g: float
    loose_density_g_cm3: float
    taps: int = 0
    fill_dev: float = 0.0  # per-fill packing deviation (standard normal)
    step_dev: float = 0.0  # per-tap-session packing deviation (AR(1), standard normal)
    truth_g: float = 0.0  # truth + packing deviation at the current density
    excess_g: float = 0.0  # unmobilised excess right after the last pour/tap
    lowered_um: float = 0.0  # net stage lowering since the last pour/tap
    added_g: float = 0.0  # grains poured on top later (effect second_pour), loose at added_loose_g_cm3
    added_loose_g_cm3: float = 0.0
    added_at_taps: int = 0  # the tap count when they were added (they compact from then on)


@dataclass
class StageMove:
    """A physical stage motion in progress (commanded by GRBL, possibly stalled)."""

    commanded_mm: float
    physical_mm: float
    end_s: float
    timer: Timer | None = None


def density_after_taps(spec: CompactionSpec, loose_g_cm3: float, taps: int) -> float:
    """Knight et al. (1995): rho(n) = max - (max - loose) / (1 + B ln(1 + n / tau))."""
    top = spec.max_density_g_cm3
    return top - (top - loose_g_cm3) / (1.0 + spec.rate * math.log1p(taps / spec.tap_scale))


def mobilised_fraction(lowered_um: float, excess_g: float, stiffness_n_m: float, slip_scale_um: float) -> float:
    """Return the share of the unmobilised excess that a lowering has moved onto the wall.

    The plate drops by ``lowered_um``; the balance spring gives back ``m E g / k`` of it as the
    load comes off, and the column slides by the rest, ``s``; friction mobilises as
    ``m = 1 - exp(-s / slip_scale_um)`` (a step at s = 0+ when the scale is 0). Solves
    ``s + m(s) E g / k = lowered`` by bisection (the left side increases with s).
    """
    if lowered_um <= 0.0:
        return 0.0
    spring_um = excess_g * 1e-3 * G_M_S2 / stiffness_n_m * 1e6
    if spring_um <= 0.0:
        return 1.0
    if slip_scale_um <= 0.0:
        return min(1.0, lowered_um / spring_um)
    lo, hi = 0.0, lowered_um
    for _ in range(60):
        s = 0.5 * (lo + hi)
        if s + spring_um * -math.expm1(-s / slip_scale_um) > lowered_um:
            hi = s
        else:
            lo = s
    return -math.expm1(-0.5 * (lo + hi) / slip_scale_um)


class World:
    """Shared physical state of a rig (see the module docstring)."""

    def __init__(self, scene: Scene, clock: SimClock, streams: RandomStreams, truth: TruthModel) -> None:
        self.scene = scene
        self.clock = clock
        self.streams = streams
        self.truth = truth
        self.column: Column | None = None
        self.stage_z_mm = scene.stepper.start_position_mm  # physical, 0 = home switch
        self._segments: list[_Segment] = [_Segment(0.0, 0.0, 0.0, 0.0)]
        self._starts: list[float] = [0.0]
        self._jumps: list[tuple[float, float]] = []  # (t, jump) for settling
        self._shakes: list[tuple[float, float]] = []  # (t, amplitude) for tap vibration
        self._listeners: list[Callable[[float], None]] = []
        self._fx = {name: scene.effect(name) for name in scene.effect_names}
        # how long a jump rings and a tap shakes the plate: older ones add nothing (see plate_load_g)
        settling, shake = self._fx.get("settling"), self._fx.get("tap_vibration")
        self._ring_span_s = 12.0 * settling.tau_s if settling is not None else math.inf
        self._shake_span_s = 12.0 * shake.decay_s if shake is not None else math.inf
        self._second_pour_armed = False

    # -- queries ---------------------------------------------------------------------
    def add_listener(self, callback: Callable[[float], None]) -> None:
        """Call ``callback(t_s)`` whenever the plate load changes course at time t_s."""
        self._listeners.append(callback)

    def density_g_cm3(self) -> float | None:
        """Mean packing density of the column now (None with no grains in the tube)."""
        c = self.column
        if c is None or c.mass_total_g <= 0.0:
            return None
        rho = density_after_taps(self.scene.compaction, c.loose_density_g_cm3, c.taps)
        if c.added_g <= 0.0:
            return rho
        # grains added on top: a layer of their own, compacting from their own loose density
        rho_added = density_after_taps(self.scene.compaction, c.added_loose_g_cm3, c.taps - c.added_at_taps)
        return (c.mass_total_g + c.added_g) / (c.mass_total_g / rho + c.added_g / rho_added)

    def height_mm(self) -> float | None:
        """Column height H = M_t / (rho pi R^2), in mm (None with no grains)."""
        c, rho = self.column, self.density_g_cm3()
        if c is None or rho is None:
            return None
        radius_cm = self.scene.rig.diameter_cm / 2.0
        return 10.0 * (c.mass_total_g + c.added_g) / (rho * math.pi * radius_cm**2)

    def plate_load_g(self, t_s: float) -> float:
        """Return the mass (g) the plate carries at time ``t_s`` (any time in the recent past too)."""
        starts = self._starts
        if t_s >= starts[-1]:
            load = self._segments[-1].value(t_s)
        else:
            load = self._segments[max(bisect.bisect_right(starts, t_s) - 1, 0)].value(t_s)
        # Events are in time order: when the newest is older than its span, _sum_recent would add
        # nothing (0.0), so it is not called; the balance asks this for every internal reading.
        jumps, shakes = self._jumps, self._shakes
        if jumps and jumps[-1][0] >= t_s - self._ring_span_s:
            load += self._ringing(t_s)
        if shakes and shakes[-1][0] >= t_s - self._shake_span_s:
            load += self._shaking(t_s)
        return load

    # -- operator ------------------------------------------------------------------------
    def pour(self, mass_total_g: float, overload_g: float) -> None:
        """Empty the tube and pour a fresh loose packing of M_t (g) under an overload Q (g)."""
        if mass_total_g <= 0.0 and overload_g <= 0.0:
            self.column = None
        else:
            self.column = Column(mass_total_g, overload_g, self._loose_density())
            self._draw_fill_deviation(self.column)
            self._disturbed(self.column)
            self._arm_second_pour()
        self._change(jump=True)

    def _arm_second_pour(self) -> None:
        """Effect ``second_pour``: after the rig's first pour, schedule the operator's second one."""
        fx = self._fx.get("second_pour")
        if fx is None or self._second_pour_armed:
            return
        self._second_pour_armed = True
        self.clock.call_later(fx.after_s, lambda: self._second_pour(fx))

    def _second_pour(self, fx) -> None:
        c = self.column
        if fx.empty_first or c is None:
            self.pour(fx.mass_g, 0.0 if c is None else c.overload_g)
        else:
            self.add_grains(fx.mass_g)

    def add_grains(self, mass_g: float) -> None:
        """Pour ``mass_g`` (g) of loose grains on top of the column (a tube with none gets a fresh pour).

        The added layer has its own loose density and compacts under the following taps; the
        column's mass, height, truth and unmobilised excess are those of everything in the tube.
        """
        c = self.column
        if c is None:
            self.pour(mass_g, 0.0)
            return
        if c.added_g > 0.0:  # a layer added before this one: fold it into one layer at the mean density
            rho = self.density_g_cm3()
            c.added_loose_g_cm3 = self.scene.compaction.loose_density_g_cm3 if rho is None else rho
        else:
            c.added_loose_g_cm3 = self._loose_density()
        c.added_g += mass_g
        c.added_at_taps = c.taps
        self._disturbed(c)
        self._change(jump=True)

    # -- tapper -------------------------------------------------------------------------
    def begin_tap_session(self) -> None:
        """A TAP command starts: the packing re-arranges (new per-step deviation)."""
        fx = self._fx.get("packing_noise")
        if fx is not None and self.column is not None:
            r = fx.step_correlation
            eps = float(self.streams.generator("packing_noise").standard_normal())
            self.column.step_dev = r * self.column.step_dev + math.sqrt(1.0 - r * r) * eps

    def tap(self) -> None:
        """One tap now: the column compacts, friction is unmobilised again, the plate shakes."""
        fx = self._fx.get("tap_vibration")
        if fx is not None:
            amplitude = fx.amplitude_g * (0.5 + self.streams.generator("tap_vibration").random())
            self._shakes.append((self.clock.now_s, amplitude))
            if len(self._shakes) > 4096:  # taps on an empty tube never reach _append's pruning
                del self._shakes[:2048]
        if self.column is None:
            return
        self.column.taps += 1
        self._disturbed(self.column)
        self._change(jump="relaxation" not in self._fx)

    # -- stage ---------------------------------------------------------------------------
    def start_move(self, commanded_mm: float, duration_s: float, *, may_stall: bool = True) -> StageMove:
        """The stepper starts moving the stage by ``commanded_mm`` (negative = down) for ``duration_s``.

        The physical motion may be less (effect ``stepper_stall``, or a mechanical end); it
        reaches the column when the move ends, or when :meth:`stop_move` cuts it short.
        """
        physical = commanded_mm
        stall = self._fx.get("stepper_stall")
        if may_stall and stall is not None and self.streams.generator("stepper_stall").random() < stall.probability:
            physical *= 1.0 - stall.lost_fraction
        bottom = -(self.scene.stepper.max_travel_mm + STAGE_OVERTRAVEL_MM)
        target = min(max(self.stage_z_mm + physical, bottom), STAGE_OVERTRAVEL_MM)
        move = StageMove(commanded_mm, target - self.stage_z_mm, self.clock.now_s + duration_s)
        move.timer = self.clock.call_at(move.end_s, lambda: self._finish_move(move, 1.0))
        return move

    def stop_move(self, move: StageMove, done_fraction: float) -> None:
        """The stepper stopped early (jog cancel, reset, alarm) after ``done_fraction`` of the move."""
        if move.timer is not None and not move.timer.cancelled:
            move.timer.cancel()
            self._finish_move(move, min(max(done_fraction, 0.0), 1.0))

    def _finish_move(self, move: StageMove, fraction: float) -> None:
        delta_mm = move.physical_mm * fraction
        move.timer = None
        self.stage_z_mm += delta_mm
        c = self.column
        if c is None or delta_mm == 0.0:
            return
        c.lowered_um = max(0.0, c.lowered_um - delta_mm * 1000.0)  # down is negative
        self._change(jump="relaxation" not in self._fx)

    # -- internals -------------------------------------------------------------------------
    def _loose_density(self) -> float:
        loose = self.scene.compaction.loose_density_g_cm3
        fx = self._fx.get("density_scatter")
        if fx is not None:
            loose += fx.loose_sd_g_cm3 * self.streams.generator("density_scatter").standard_normal()
        return min(loose, self.scene.compaction.max_density_g_cm3 - 1e-6)

    def _draw_fill_deviation(self, c: Column) -> None:
        if "packing_noise" in self._fx:
            gen = self.streams.generator("packing_noise")
            c.fill_dev, c.step_dev = (float(v) for v in gen.standard_normal(2))

    def _disturbed(self, c: Column) -> None:
        """Pour or tap: new truth at the new density, friction unmobilised again."""
        rho = self.density_g_cm3()
        m = c.mass_total_g + c.added_g  # what is in the tube, grains added later included
        truth = self.truth.apparent_mass_g(m, c.overload_g, rho) if rho is not None else c.overload_g
        fx = self._fx.get("packing_noise")
        if fx is not None and rho is not None:
            gravity = self.truth.apparent_mass_g(m, 0.0, rho)
            sd = packing_sd_g(fx, gravity, self.truth.m_inf_g(rho))
            w = fx.fill_fraction
            truth += sd * (math.sqrt(w) * c.fill_dev + math.sqrt(1.0 - w) * c.step_dev)
        c.truth_g = min(max(truth, 0.0), m + c.overload_g)
        mob = self._fx.get("mobilisation")
        c.excess_g = 0.0 if mob is None else mob.excess_fraction * (m + c.overload_g - c.truth_g)
        c.lowered_um = 0.0

    def _target_g(self) -> float:
        c = self.column
        if c is None:
            return 0.0
        mob = self._fx.get("mobilisation")
        if mob is None or c.excess_g <= 0.0:
            return c.truth_g
        m = mobilised_fraction(c.lowered_um, c.excess_g, self.scene.rig.plate_stiffness_n_m, mob.slip_scale_um)
        return c.truth_g + (1.0 - m) * c.excess_g

    def _change(self, *, jump: bool) -> None:
        """Start a new load segment now toward the current target, and tell the listeners."""
        now = self.clock.now_s
        before = self._segments[-1].value(now)
        target = self._target_g()
        relax = self._fx.get("relaxation")
        tau = 0.0 if (jump or relax is None) else relax.tau_s
        self._append(_Segment(now, target if tau == 0.0 else before, target, tau))
        if tau == 0.0 and target != before and "settling" in self._fx:
            self._jumps.append((now, target - before))
        for callback in self._listeners:
            callback(now)

    def _append(self, segment: _Segment) -> None:
        if segment.t0_s == self._starts[-1]:
            self._segments[-1] = segment  # same instant: the later change wins
        else:
            self._segments.append(segment)
            self._starts.append(segment.t0_s)
        horizon = segment.t0_s - HISTORY_S
        while len(self._starts) > 2 and self._starts[1] < horizon:
            del self._segments[0], self._starts[0]
        self._jumps = [j for j in self._jumps if j[0] >= horizon]
        self._shakes = [s for s in self._shakes if s[0] >= horizon]

    def _ringing(self, t_s: float) -> float:
        fx = self._fx["settling"]
        return _sum_recent(self._jumps, t_s, self._ring_span_s, lambda jump, dt: settling_g(jump, dt, fx))

    def _shaking(self, t_s: float) -> float:
        fx = self._fx["tap_vibration"]
        return _sum_recent(self._shakes, t_s, self._shake_span_s, lambda a, dt: vibration_g(a, dt, fx))


def _sum_recent(events: list[tuple[float, float]], t_s: float, span_s: float, term) -> float:
    """Sum ``term(value, t_s - t0)`` over time-ordered events in [t_s - span_s, t_s], newest first."""
    total = 0.0
    for t0, value in reversed(events):
        if t0 > t_s:
            continue
        if t0 < t_s - span_s:
            break
        total += term(value, t_s - t0)
    return total
