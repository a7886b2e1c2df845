"""How far a GRBL stage runs after the driver decides to stop it, and the final approach that bounds it.

Pure arithmetic, no I/O.  A corrupted jog line (``Z-0.030`` read as ``Z-0.30``) is caught only
when a status report shows the stage past its target; by then it still has to travel:

* the distance covered until the next report shows it (one report interval, measured);
* the step segments the firmware has already prepared, which run as planned after a jog cancel
  (``0x85``): stepper.c keeps 5 segments of 10 ms, ``SEGMENT_LEAD_S``;
* the deceleration at the configured acceleration (``$122``), ``v^2 / 2a``.

At the lowering feed of 6 mm/min (100 um/s) with ``$122=5`` that is about 0.75 + 5 + 1 um beyond
the report tolerance: more than the 5 um the plate may overshoot.  So a move whose worst case
exceeds the bar is made in two legs: a fast leg that ends ``approach_um`` short of the target,
far enough that its own runaway stops short of (or at) the final target, and a final approach at
a feed slow enough that a runaway of that leg stops within the bar.  A stage that moves where
it is told pays one more short jog per move.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

SEGMENT_LEAD_S = 5 * 0.01  # stepper.c: SEGMENT_BUFFER_SIZE 6 (5 filled) x DT_SEGMENT (1 / 100 s)
RUNAWAY_BAR_UM = 5.0  # how far past its target the plate may ever come to rest
MIN_FEED_MM_MIN = 1.0  # planner.c MINIMUM_FEED_RATE: GRBL runs slower blocks at this feed
_MARGIN = 0.8  # the final approach is planned for 80 % of the bar


def stopping_um(speed_um_s: float, accel_um_s2: float, report_interval_s: float) -> float:
    """Travel from the moment a report could show the stage at a point until it is at rest, in um.

    One report interval at ``speed_um_s``, the firmware's prepared segments (``SEGMENT_LEAD_S``),
    then the deceleration ``v^2 / 2a``.
    """
    return speed_um_s * (report_interval_s + SEGMENT_LEAD_S) + speed_um_s * speed_um_s / (2.0 * accel_um_s2)


def poll_interval_s(speed_um_s: float, tolerance_um: float, longest_s: float) -> float:
    """The pause between status polls: half the tolerance of travel, within 2 ms .. ``longest_s``."""
    return min(longest_s, max(0.002, 0.5 * tolerance_um / speed_um_s))


def poll_pause_s(room_um: float, speed_um_s: float, dense_s: float, longest_s: float) -> float:
    """The pause before the next status poll of a stage that has ``room_um`` left inside its move.

    A stage moving at ``speed_um_s`` (the jog's feed: the speed the dense interval is computed
    from) cannot leave the move before ``room_um / speed_um_s``, so no poll before then can show
    it outside; the next one is made then, and never sooner than ``dense_s`` (the interval of
    ``poll_interval_s``) nor later than ``longest_s``.  A stage that leaves the move at the
    earliest moment is seen within ``dense_s`` (and a poll's latency) after it left, as with
    polls every ``dense_s``: the guard's worst case (``plan_move``) is unchanged, and a move
    with room to spare is polled less often (a 200 um leg: some 15 polls, not 250).
    """
    return min(longest_s, max(dense_s, room_um / speed_um_s))


@dataclass(frozen=True)
class Approach:
    """How one move is made: ``fast_um`` at ``feed_mm_min``, then ``approach_um`` at ``approach_feed_mm_min``.

    ``fast_um`` is 0 when the whole move is a final approach; ``approach_um`` is 0 when the
    worst case of a single jog is within the bar (no final approach is needed).
    """

    fast_um: float
    feed_mm_min: float
    approach_um: float
    approach_feed_mm_min: float
    worst_over_um: float  # the planned worst case: how far past the target a runaway can come to rest


def plan_move(distance_um: float, *, feed_mm_min: float, accel_mm_s2: float, tolerance_um: float,
              latency_s: float, longest_poll_s: float, bar_um: float = RUNAWAY_BAR_UM) -> Approach:
    """Split a move of ``distance_um`` (> 0) so that a runaway of either leg stops within ``bar_um``.

    ``tolerance_um`` is how far past its target a report may show the stage before the jog is
    cancelled; ``latency_s`` the measured time a poll takes on top of the pause between polls.
    """
    accel_um_s2 = accel_mm_s2 * 1000.0
    worst = _worst_um(feed_mm_min, accel_um_s2, tolerance_um, latency_s, longest_poll_s)
    if worst <= bar_um:
        return Approach(distance_um, feed_mm_min, 0.0, feed_mm_min, worst)
    slow = _approach_feed(feed_mm_min, accel_um_s2, tolerance_um, latency_s, longest_poll_s, _MARGIN * bar_um)
    # the fast leg's own runaway comes to rest no further than `worst - tolerance` past its end:
    # ending that far short of the target, it stops short of the target, or at it
    approach_um = float(min(math.ceil(worst), math.floor(distance_um)))
    slow_worst = _worst_um(slow, accel_um_s2, tolerance_um, latency_s, longest_poll_s)
    return Approach(distance_um - approach_um, feed_mm_min, approach_um, slow, slow_worst)


def _worst_um(feed_mm_min: float, accel_um_s2: float, tolerance_um: float, latency_s: float,
              longest_poll_s: float) -> float:
    speed = feed_mm_min * 1000.0 / 60.0
    interval = poll_interval_s(speed, tolerance_um, longest_poll_s) + latency_s
    return tolerance_um + stopping_um(speed, accel_um_s2, interval)


def _approach_feed(feed_mm_min: float, accel_um_s2: float, tolerance_um: float, latency_s: float,
                   longest_poll_s: float, bar_um: float) -> float:
    """The fastest feed (0.1 mm/min steps, at least GRBL's 1 mm/min) whose worst case is within ``bar_um``."""
    feed = feed_mm_min
    while feed > MIN_FEED_MM_MIN and _worst_um(feed, accel_um_s2, tolerance_um, latency_s, longest_poll_s) > bar_um:
        feed = round(feed - 0.1, 1)
    return max(feed, MIN_FEED_MM_MIN)


class Verdict(Enum):
    """What a position at rest, after a jog was cancelled on a report outside its move, means."""

    LEG_ENDED_EARLY = "a fast leg ran past its end and stopped inside the whole move: the approach finishes it"
    REPORT_WAS_WRONG = "the stage is at rest inside the move: the report was corrupted, or it was stopped in time"
    STOPPED_IN_TIME = "the stage went the wrong way and was stopped within the bar behind its start: finish the move"
    RUNAWAY = "the stage is at rest outside the move: it ran away"


@dataclass(frozen=True)
class Judgement:
    """A ``Verdict`` with the position it is about and, for a runaway, the sentence that says so."""

    verdict: Verdict
    where_um: float
    what: str = ""


@dataclass(frozen=True)
class RunawayGuard:
    """The runaway rule of one jog from ``start_um`` to ``target_um``: positions in, a verdict out.

    A report further than ``tolerance_um`` past the target, or back past the start, is outside the
    move: the driver cancels the jog (0x85) and, once the stage is at rest, asks ``judge`` what the
    position at rest means.  ``span_um`` is the whole move (start, target) this jog is a leg of,
    if it is one: a fast leg that stops inside the span has not run away.  ``slack_um`` is how far
    behind the start a stage sent the wrong way may come to rest and the move still be finished
    from there (the runaway bar: a lost byte that reversed a slow jog).
    """

    start_um: float
    target_um: float
    tolerance_um: float
    span_um: tuple[float, float] | None = None
    slack_um: float = 0.0

    def inside(self, z_um: float) -> bool:
        """Whether ``z_um`` is within the move (the tolerance beyond its target and behind its start)."""
        return _inside(z_um, self.start_um, self.target_um, self.tolerance_um)

    def room_um(self, z_um: float) -> float:
        """How far the stage at ``z_um`` can go, ahead or back, before it is outside the move (um; < 0 outside)."""
        direction = 1.0 if self.target_um >= self.start_um else -1.0
        past_um, back_um = (z_um - self.target_um) * direction, (self.start_um - z_um) * direction
        return self.tolerance_um - max(past_um, back_um)

    def past(self, z_um: float) -> bool:
        """Whether ``z_um`` is beyond this jog's target by more than the tolerance."""
        return _past(z_um, self.start_um, self.target_um, self.tolerance_um)

    def restarted_at(self, z_um: float) -> RunawayGuard:
        """The rule for finishing the move from ``z_um``, where the stage stopped behind its start."""
        span = None if self.span_um is None else (z_um, self.span_um[1])
        return RunawayGuard(z_um, self.target_um, self.tolerance_um, span, self.slack_um)

    def judge(self, rest_um: float | None, last_um: float | None, reported_um: float) -> Judgement:
        """Judge the stage at rest at ``rest_um`` (None: it did not come to rest in time).

        ``last_um`` is the last report read while waiting, ``reported_um`` the report that made
        the driver cancel; the runaway is described at the first of rest, last and reported known.
        """
        start_um, target_um = self.start_um, self.target_um
        if self.span_um is not None:
            if rest_um is not None and self.past(rest_um) and _inside(rest_um, *self.span_um, self.tolerance_um):
                return Judgement(Verdict.LEG_ENDED_EARLY, rest_um)
            start_um, target_um = self.span_um
        if rest_um is not None and _inside(rest_um, start_um, target_um, self.tolerance_um):
            return Judgement(Verdict.REPORT_WAS_WRONG, rest_um)
        where_um = next(z for z in (rest_um, last_um, reported_um) if z is not None)
        direction = 1.0 if target_um >= start_um else -1.0
        if rest_um is not None and 0.0 < (start_um - rest_um) * direction <= self.slack_um:
            return Judgement(Verdict.STOPPED_IN_TIME, rest_um)
        if (where_um - target_um) * direction > self.tolerance_um:
            what = f"ran {(where_um - target_um) * direction:.1f} um past the commanded {target_um:.3f} um"
        else:
            what = (f"moved {(start_um - where_um) * direction:.1f} um the wrong way (start {start_um:.3f} um, "
                    f"commanded {target_um:.3f} um)")
        return Judgement(Verdict.RUNAWAY, where_um, what)


def _past(z_um: float, start_um: float, target_um: float, tolerance_um: float) -> bool:
    direction = 1.0 if target_um >= start_um else -1.0
    return (z_um - target_um) * direction > tolerance_um


def _inside(z_um: float, start_um: float, target_um: float, tolerance_um: float) -> bool:
    direction = 1.0 if target_um >= start_um else -1.0
    past_um, back_um = (z_um - target_um) * direction, (start_um - z_um) * direction
    return past_um <= tolerance_um and back_um <= tolerance_um
