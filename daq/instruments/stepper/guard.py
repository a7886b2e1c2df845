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
