"""``StoreWriter``: a RunEngine callback that stores a ``fill_plan`` run in the run store.

Subscribed to a RunEngine (``RE.subscribe(StoreWriter(db_url))``), it turns the documents of
each ``fill_plan`` run into one stored run through the store's own writer
(``daq.store.writer.RunWriter``), as ``daq run`` writes it: the run row (status ``running``) at
the start document, every balance reading (stream ``readings``), every step with its readings
(stream ``primary``), and at the stop document the final status, reason and, if the plate was
left away from its start, the ``plate_not_returned`` event.  ``daq runs`` lists the run and
``daq serve`` fits it like any other.

The run's ``client_id`` is the start document's uid, so storing is idempotent per run: the
documents of a run already in the store (replayed, or sent twice) are skipped, with one log
line.  Documents of other plans (``bp.scan``, ``bp.count``) are ignored.

As ``daq run`` does, it refuses a fill on a rig whose last run left the plate away from its start
(aborted, failed, or a writer that died), unless the plan says the plate was checked
(``fill_plan(..., plate_checked=True)``, stored as a ``plate_checked`` event): it raises
``PlateNotChecked`` at the start document, which ends the plan there, before anything moves.  A run whose stop
document carries no ``outcome`` event (a halt, a RunEngine that died) is stored ``aborted`` or
``failed`` with the plate at an unknown position, so that ``daq run`` asks for it to be checked.
"""

from __future__ import annotations

import logging
from typing import Any

from sqlalchemy import Engine, select
from sqlalchemy.exc import SQLAlchemyError

from daq.errors import DaqError
from daq.procedure.plan import FillMetadata
from daq.store import make_engine, resolve_db_url
from daq.store.plate import PLATE_CHECKED, PLATE_NOT_RETURNED, PlateLeft
from daq.store.plate_query import unchecked_plate
from daq.store.record import RigInfo, RunHeader, RunStatus, StepRecord
from daq.store.schema import Run
from daq.store.writer import RunWriter

log = logging.getLogger(__name__)


class PlateNotChecked(DaqError):
    """The rig's last run left the plate away from its start, and the plan does not say it was checked."""


class StoreWriter:
    """Write each ``fill_plan`` run's documents into the run store at ``db_url`` (default: ``daq``'s).

    ``engine`` (from ``daq.store.make_engine``) may be given instead of a URL; ``writer_options``
    go to ``RunWriter`` (``flush_interval_s``, ``heartbeat_interval_s``, ...).
    """

    def __init__(self, db_url: str | None = None, *, engine: Engine | None = None, **writer_options: Any) -> None:
        self.engine = engine if engine is not None else make_engine(resolve_db_url(db_url))
        self.writer_options = writer_options
        self.run_ids: dict[str, int] = {}  # start uid -> stored run id, for the runs this writer stored
        self._open: _OpenRun | None = None

    def __call__(self, name: str, doc: dict[str, Any]) -> None:
        """Take one document (the RunEngine calls this for every document it emits)."""
        handler = getattr(self, f"_{name}", None)
        if handler is not None:
            handler(doc)

    def close(self) -> None:
        """Release the database connections."""
        self.engine.dispose()

    def _start(self, doc: dict[str, Any]) -> None:
        header = doc.get("silolab")
        if not isinstance(header, dict):
            return  # not a fill
        if self._open is not None:
            log.warning("run %s had no stop document; its store run stays open", self._open.uid)
            self._open = None
        with self.engine.connect() as conn:
            existing = conn.scalar(select(Run.id).where(Run.client_id == doc["uid"]))
        if existing is not None:
            log.info("run %s is already stored (run %s): its documents are skipped", doc["uid"], existing)
            return
        try:
            found = unchecked_plate(self.engine, header["rig"]["name"])
        except SQLAlchemyError:
            found = None  # a store without runs' tables yet (created by the writer below)
        if found is not None and not header.get("plate_checked"):
            ended = "ended" if found.writer_gone is None else f"was cut off ({found.writer_gone}), likely"
            raise PlateNotChecked(f"run {found.run_id} on rig {found.rig!r} {ended} with the plate "
                                  f"{found.plate.describe()}: check that the tube is empty and the stage free to "
                                  "move, then run the fill with plate_checked=True")
        acknowledged = [(PLATE_CHECKED, found.acknowledgement())] if found is not None else []
        writer = RunWriter(self.engine, **self.writer_options)
        run_id = writer.start_run(_run_header(header, doc["uid"]), acknowledged)
        self.run_ids[doc["uid"]] = run_id
        self._open = _OpenRun(doc["uid"], writer, header, header["config"].get("stage_home_um", 0.0))

    def _descriptor(self, doc: dict[str, Any]) -> None:
        if self._open is not None and doc["run_start"] == self._open.uid:
            self._open.streams[doc["uid"]] = doc.get("name", "primary")

    def _event(self, doc: dict[str, Any]) -> None:
        run = self._open
        stream = run.streams.get(doc["descriptor"]) if run is not None else None
        if run is None or stream is None:
            return
        data = doc["data"]
        if stream == "readings":
            keys = run.header["keys"]
            step = int(data["step_index"])
            run.writer.add_reading(t_s=float(data["t_s"]), mass_g=float(data[keys["mass_g"]]),
                                   stable=bool(data[keys["stable"]]), phase=str(data["phase"]),
                                   step_index=None if step < 0 else step)
        elif stream == "primary":
            run.writer.add_step(StepRecord(**{name: data[name] for name in StepRecord.__dataclass_fields__}))
        elif stream == "outcome":
            run.outcome = dict(data)

    def _stop(self, doc: dict[str, Any]) -> None:
        run = self._open
        if run is None or doc["run_start"] != run.uid:
            return
        self._open = None
        events: list[tuple[str, str]] = []
        if run.outcome is not None:
            status, reason = RunStatus(run.outcome["status"]), str(run.outcome["reason"])
            if run.outcome["plate_left"]:
                events.append((PLATE_NOT_RETURNED, str(run.outcome["plate_left"])))
        else:  # no outcome: the plan was halted or died; nothing says where the plate is
            status = RunStatus.FAILED if doc.get("exit_status") == "fail" else RunStatus.ABORTED
            reason = f"the RunEngine ended the run ({doc.get('exit_status')}: {doc.get('reason') or 'no reason'}) " \
                     "before the fill recorded its outcome"
            events.append((PLATE_NOT_RETURNED, PlateLeft(position_um=None, offset_um=None,
                                                         start_um=round(float(run.home_um), 3),
                                                         stopped=False).detail()))
        run.writer.finish(status, reason, events)


class _OpenRun:
    """The store side of one fill run while its documents come in."""

    def __init__(self, uid: str, writer: RunWriter, header: dict[str, Any], home_um: float) -> None:
        self.uid, self.writer, self.header, self.home_um = uid, writer, header, home_um
        self.streams: dict[str, str] = {}  # descriptor uid -> stream name
        self.outcome: dict[str, Any] | None = None


def _run_header(header: dict[str, Any], uid: str) -> RunHeader:
    """The store's run header from the start document's ``silolab`` entry (see ``daq.bluesky.fill``)."""
    return RunHeader(rig=RigInfo(**header["rig"]), mass_total_g=header["mass_total_g"],
                     overload_g=header["overload_g"], diameter_cm=header["diameter_cm"],
                     taps_per_step=header["taps_per_step"], lower_um=header["lower_um"],
                     steps_planned=header["steps_planned"], devices=header["devices"],
                     config={**header["config"], "bluesky": {**header["config"].get("bluesky", {}), "run_uid": uid}},
                     campaign=header["campaign"], metadata=FillMetadata(**header["metadata"]),
                     software_version=header["software_version"], client_id=uid)
