"""Campaigns: many fills in a row on one rig, each one ``run_fill``, stored as it goes.

A campaign is a list of fills (poured mass, overload); every fill is its own run with its own
status, exactly as ``daq run`` makes it.  A stop request (Ctrl-C) ends the current fill as
aborted — kept — and the campaign after it.  The bench time of each fill is measured on the rig's
clock (simulated seconds on a simulated rig: taps, lowering and relaxation as the scene has them).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from daq.interfaces import RunRecorder
from daq.procedure.devices import Bench
from daq.procedure.fill import FillResult, StopToken, run_fill
from daq.procedure.plan import FillPlan
from daq.store.record import RunStatus


@dataclass(frozen=True)
class FillSpec:
    """One fill of a campaign: what the operator pours and puts on top."""

    mass_total_g: float
    overload_g: float = 0.0


@dataclass
class CampaignResult:
    """What a campaign acquired: run ids by outcome and the bench time of each completed fill."""

    run_ids: list[int] = field(default_factory=list)
    completed: list[int] = field(default_factory=list)
    failed: list[tuple[int, str]] = field(default_factory=list)
    aborted: list[tuple[int, str]] = field(default_factory=list)
    fill_times_s: list[float] = field(default_factory=list)  # completed fills, on the rig's clock
    stopped_early: bool = False

    @property
    def mean_fill_time_s(self) -> float:
        """Mean bench time of a completed fill (s, rig clock); NaN if none completed."""
        return sum(self.fill_times_s) / len(self.fill_times_s) if self.fill_times_s else math.nan


def series(masses_g: Sequence[float], fills: int, overload_g: float = 0.0) -> list[FillSpec]:
    """Return ``fills`` fills at each mass (mass by mass, as a lab works through a series)."""
    return [FillSpec(float(m), float(overload_g)) for m in masses_g for _ in range(fills)]


def run_campaign(
    fills: Sequence[FillSpec], template: FillPlan, bench: Bench, writer: RunRecorder, *, campaign: str,
    stop: StopToken, on_fill: Callable[[int, FillSpec, FillResult], None] | None = None,
    config: dict[str, Any] | None = None, software_version: str = "",
) -> CampaignResult:
    """Acquire every fill in order with ``template``'s procedure; return what was acquired."""
    result = CampaignResult()
    for i, spec in enumerate(fills):
        if stop.requested:
            result.stopped_early = True
            break
        plan = replace(template, mass_total_g=spec.mass_total_g, overload_g=spec.overload_g)
        started_s = bench.clock.monotonic()
        fill = run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator, stop=stop,
                        campaign=campaign, config=config, software_version=software_version)
        record(result, fill.run_id, fill.status, fill.reason, bench.clock.monotonic() - started_s)
        if on_fill is not None:
            on_fill(i, spec, fill)
    return result


def record(result: CampaignResult, run_id: int, status: RunStatus, reason: str, elapsed_s: float) -> None:
    """Add one fill's outcome to ``result`` (its run, and the bench time it took if it completed)."""
    result.run_ids.append(run_id)
    if status is RunStatus.COMPLETED:
        result.completed.append(run_id)
        result.fill_times_s.append(elapsed_s)
    elif status is RunStatus.ABORTED:
        result.aborted.append((run_id, reason))
        result.stopped_early = True
    else:
        result.failed.append((run_id, reason.splitlines()[0] if reason else ""))
