"""Stop criteria of the procedure (pure; no I/O, no clock): relaxed mass, saturated density.

After the plate is lowered, the apparent mass decreases monotonically to an asymptote
(docs/theory/experiment.md).  We call it relaxed when the readings of the last ``window_s``
seconds no longer trend: the least-squares slope times the window length (the drift the
window would show without noise) is at most ``tolerance_g``.  A slope, unlike the spread
max - min, is not fooled by reading noise: its standard error falls as the window fills,
so noisy but flat readings pass, and a slow decay buried in noise does not.  The relaxed
value is the least-squares line at the window's end (the newest reading's time), not the window
mean, which lags half a window behind a decay.  Even so, stopping an exponential decay with time
constant tau when its drift over the window w reaches the tolerance leaves about
tolerance x tau / w above the asymptote (0.025 g for 0.01 g, tau = 5 s, w = 2 s): keep the
tolerance small against the error bars of the lightest fills.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from daq.procedure.plan import RelaxCriterion


@dataclass(frozen=True)
class RelaxState:
    """Where the relaxation stands: ``relaxed``, the value ``mass_g`` at the window's end, its drift."""

    relaxed: bool
    mass_g: float
    drift_g: float
    n: int


class RelaxTracker:
    """Feed it ``(t_s, mass_g)`` readings after a move; it says when the mass has relaxed.

    Parameters
    ----------
    criterion : RelaxCriterion
        Window, tolerance and minimum wait.
    t0_s : float
        Time the move ended (readings before ``t0_s + min_wait_s`` never count as relaxed).
    """

    def __init__(self, criterion: RelaxCriterion, t0_s: float) -> None:
        self.criterion, self.t0_s = criterion, t0_s
        self._window: deque[tuple[float, float]] = deque()

    def add(self, t_s: float, mass_g: float) -> RelaxState:
        """Add one reading and return the state of the window ending at it."""
        self._window.append((t_s, mass_g))
        # Keep the newest reading at or before the window's start, so that the window spans
        # the full window_s as soon as readings cover it (samples rarely fall on its edge).
        while len(self._window) >= 2 and self._window[1][0] <= t_s - self.criterion.window_s:
            self._window.popleft()
        return self.state()

    def state(self) -> RelaxState:
        """Return the current state (``relaxed`` False until the window spans ``window_s``)."""
        times = [t for t, _ in self._window]
        masses = [m for _, m in self._window]
        mean = sum(masses) / len(masses) if masses else float("nan")
        slope = _slope(times, masses) if len(times) >= 3 else 0.0
        at_end = mean + slope * (times[-1] - sum(times) / len(times)) if masses else mean
        drift = abs(slope) * self.criterion.window_s if len(times) >= 3 else float("inf")
        full = bool(times) and times[-1] - times[0] >= self.criterion.window_s - 1e-9
        waited = bool(times) and times[-1] - self.t0_s >= self.criterion.min_wait_s
        return RelaxState(relaxed=full and waited and drift <= self.criterion.tolerance_g,
                          mass_g=at_end, drift_g=drift, n=len(masses))


def density_has_plateaued(densities_g_cm3: list[float], *, rises: int, threshold_g_cm3: float) -> bool:
    """Return whether compaction has, with confidence, stopped raising the density.

    Fit a line to the last ``rises + 1`` step densities; the fitted rise over the window is
    ``slope * rises``.  True when even its upper bound, ``(slope + 2 se) * rises`` with ``se``
    the slope's standard error from the fit residuals, is below ``threshold_g_cm3``.  A fit,
    not the difference of two steps, and a bound, not the estimate: the gauge's noise on a
    short column can exceed the late rise per step, and a noisy low reading must not end a
    fill that is still compacting (a column too short to tell runs its K steps).
    """
    if threshold_g_cm3 <= 0 or rises < 2 or len(densities_g_cm3) < rises + 1:
        return False
    y = densities_g_cm3[-(rises + 1):]
    x = [float(i) for i in range(len(y))]
    slope = _slope(x, y)
    mx, my = sum(x) / len(x), sum(y) / len(y)
    sxx = sum((xi - mx) ** 2 for xi in x)
    residual = sum((yi - my - slope * (xi - mx)) ** 2 for xi, yi in zip(x, y, strict=True))
    se = (residual / (len(x) - 2) / sxx) ** 0.5
    return (slope + 2.0 * se) * rises < threshold_g_cm3


def _slope(x: list[float], y: list[float]) -> float:
    """Return the least-squares slope of ``y`` against ``x`` (0 for a degenerate ``x``)."""
    n = len(x)
    mx, my = sum(x) / n, sum(y) / n
    # lists, not generators, summed in the same order (the same floats): called at every reading
    sxx = sum([(xi - mx) ** 2 for xi in x])
    if sxx == 0.0:
        return 0.0
    return sum([(xi - mx) * (yi - my) for xi, yi in zip(x, y, strict=True)]) / sxx
