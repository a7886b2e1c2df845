"""Find in the store the plate record a rig's last run left (``daq/store/plate.py`` has the record).

``daq run`` asks before a fill whether the last run on its rig left the plate away from its start
and nobody acknowledged it; so does the Bluesky plan's store.
"""

from __future__ import annotations

import json

from sqlalchemy import Engine, inspect, select
from sqlalchemy.orm import Session

from .plate import PLATE_NOT_RETURNED, PlateLeft, UncheckedPlate
from .record import RunStatus
from .recovery import writer_gone
from .schema import Rig, Run, RunEvent, Step


def unchecked_plate(engine: Engine, rig_name: str) -> UncheckedPlate | None:
    """Return the plate record of the last run on rig ``rig_name``, if that run left one.

    Only the last run counts: every fill starts by bringing the plate to its home position, so
    a later run that ended at its start (or that left its own record) supersedes an earlier one.
    A run whose writer died left no record and counts as one (see the module's docstring); a
    run still being written does not.  A store without the tables yet (a new database) has no
    record.
    """
    if not inspect(engine).has_table(RunEvent.__tablename__):
        return None
    with Session(engine) as session:
        last = session.scalar(select(Run).join(Rig, Run.rig_id == Rig.id).where(Rig.name == rig_name)
                              .order_by(Run.id.desc()).limit(1))
        if last is None:
            return None
        detail = session.scalar(select(RunEvent.detail).where(RunEvent.run_id == last.id,
                                                              RunEvent.kind == PLATE_NOT_RETURNED)
                                .order_by(RunEvent.id.desc()).limit(1))
        if detail is None:
            return _left_by_a_dead_writer(session, last, rig_name)
    try:
        plate = PlateLeft.from_detail(detail)
    except (ValueError, TypeError, AttributeError):  # written by hand or by another tool: still a record
        plate = PlateLeft(position_um=None, offset_um=None, start_um=0.0, stopped=False)
    return UncheckedPlate(run_id=last.id, rig=rig_name, plate=plate)


def _left_by_a_dead_writer(session: Session, run: Run, rig_name: str) -> UncheckedPlate | None:
    why: str | None = None
    if run.status == RunStatus.INTERRUPTED.value:
        why = run.status_reason or "interrupted"
    elif run.status == RunStatus.RUNNING.value:
        why = writer_gone(run)
    if why is None:
        return None  # it ended at its start, or a live writer is writing it now
    try:
        start_um = float(json.loads(run.config_json or "{}")["stage_home_um"])
    except (ValueError, TypeError, KeyError):
        start_um = 0.0  # written before the run recorded its home: machine zero, where homing puts it
    offset_um = session.scalar(select(Step.plate_position_um).where(Step.run_id == run.id)
                               .order_by(Step.step_index.desc()).limit(1))
    position_um = None if offset_um is None else round(start_um + offset_um, 3)
    plate = PlateLeft(position_um=position_um, offset_um=None if offset_um is None else round(offset_um, 3),
                      start_um=round(start_um, 3), stopped=False)
    return UncheckedPlate(run_id=run.id, rig=rig_name, plate=plate, writer_gone=why)
