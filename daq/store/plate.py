"""Where a fill left the plate: the record a stopped or failed fill leaves, and its acknowledgement.

A fill that ends away from its start (aborted, failed, or a return that did not get there)
appends a ``plate_not_returned`` event to its run, in the same transaction as its final
status.  Its detail is a JSON object::

    {"position_um": -60.0, "offset_um": -60.0, "start_um": 0.0, "stopped": true}

``position_um`` is the last position the controller reported (machine Z, um; negative =
lowered; null if it never reported one), ``offset_um`` = position_um - start_um, and
``stopped`` says whether the stage was seen stopped after the fill ended (false: the stop was
itself interrupted, so the plate may be anywhere between the last report and the target).

A fill whose writer died (``kill -9``, a crash, a power cut) records nothing at its end.  Its
run is ``interrupted`` (or still ``running`` with its writer gone, see ``recovery``), and the
plate was most likely left lowered: it counts as a record too, built from what the store holds,
the last committed step's ``plate_position_um`` and the run's ``stage_home_um``, with
``stopped`` false (the plate may have gone on moving towards the next step's target).

``daq run`` on the same rig then refuses to start until the operator acknowledges it with
``--plate-checked``; the new run records that as a ``plate_checked`` event whose detail names
the earlier run: ``{"run_id": 7, "position_um": -60.0, ...}``.  No table or column is added:
events are the store's append-only audit trail (``run_events.kind`` is free text), so a store
written before this module reads the same, and its runs simply have no such event.

This module is the record only (values and their JSON, no database), so that the procedure can
build it; ``daq/store/plate_query.py`` finds the last one on a rig in the store.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

PLATE_NOT_RETURNED = "plate_not_returned"
PLATE_CHECKED = "plate_checked"


@dataclass(frozen=True)
class PlateLeft:
    """Where a fill left the plate (the detail of a ``plate_not_returned`` event); um, machine Z."""

    position_um: float | None
    offset_um: float | None
    start_um: float
    stopped: bool

    def detail(self) -> str:
        """The event's detail: this record as one JSON object."""
        return json.dumps(asdict(self), sort_keys=True)

    def describe(self) -> str:
        """In words, e.g. 'left at -60.000 um, -60.000 um from its start 0.000 um'."""
        if self.position_um is None or self.offset_um is None:
            return f"left at an unknown position (its start was {self.start_um:.3f} um)"
        where = f"left at {self.position_um:.3f} um, {self.offset_um:+.3f} um from its start {self.start_um:.3f} um"
        return where if self.stopped else f"{where} when last reported, and not seen stopped"

    @classmethod
    def from_detail(cls, text: str) -> PlateLeft:
        """Read the record back from a run event's JSON ``detail`` (positions in um)."""
        data: dict[str, Any] = json.loads(text)
        return cls(position_um=data.get("position_um"), offset_um=data.get("offset_um"),
                   start_um=float(data.get("start_um", 0.0)), stopped=bool(data.get("stopped", False)))


@dataclass(frozen=True)
class UncheckedPlate:
    """The last run on a rig left the plate away from its start, and nobody has acknowledged it."""

    run_id: int
    rig: str
    plate: PlateLeft
    writer_gone: str | None = None  # set when the run recorded nothing at its end: why its writer is gone

    def acknowledgement(self) -> str:
        """The ``plate_checked`` event's detail for the run that acknowledges this one."""
        return json.dumps({"run_id": self.run_id, **asdict(self.plate)}, sort_keys=True)
