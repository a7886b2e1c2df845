"""A fill as a Bluesky plan on the simulated rig: documents, the stored run, stops and aborts.

References: event-model's own JSON schemas for every document; the store's rows against the
documents the plan emitted; and, for the physics, ``daq``'s procedure (``run_fill``) on the same
scene and seed, a second implementation of the same fill.
"""

from __future__ import annotations

import json
import threading
from typing import Any

import pytest

from tests.test_bluesky.conftest import requires_extra

requires_extra()  # the whole module is skipped, saying why, without the bluesky extra

from event_model import DocumentNames, schema_validators  # noqa: E402
from sqlalchemy import select  # noqa: E402
from sqlalchemy.orm import Session  # noqa: E402

from daq.bluesky import StoreWriter, fill_plan  # noqa: E402
from daq.errors import PlanError  # noqa: E402
from daq.procedure.fill import PLATE_AT_START_UM, StopToken, run_fill  # noqa: E402
from daq.procedure.plan import FillPlan  # noqa: E402
from daq.rig.bench import open_sim_bench, sim_fill_metadata  # noqa: E402
from daq.store import make_engine  # noqa: E402
from daq.store.plate import PLATE_NOT_RETURNED  # noqa: E402
from daq.store.plate_query import unchecked_plate  # noqa: E402
from daq.store.schema import Reading, Run, RunEvent, Step  # noqa: E402
from daq.store.writer import RunWriter  # noqa: E402

FILL = dict(mass_total_g=120.0, taps=5, lower_um=30.0, steps=4)


def _events(docs: list[tuple[str, dict[str, Any]]], stream: str) -> list[dict[str, Any]]:
    names = {d["uid"]: d["name"] for n, d in docs if n == "descriptor"}
    return [d["data"] for n, d in docs if n == "event" and names[d["descriptor"]] == stream]


def _stored(db_url: str) -> tuple[list[Run], list[Step], list[Reading], list[RunEvent]]:
    engine = make_engine(db_url)
    try:
        with Session(engine) as session:
            runs = list(session.scalars(select(Run).order_by(Run.id)))
            steps = list(session.scalars(select(Step).order_by(Step.run_id, Step.step_index)))
            readings = list(session.scalars(select(Reading).order_by(Reading.id)))
            events = list(session.scalars(select(RunEvent).order_by(RunEvent.id)))
            session.expunge_all()
    finally:
        engine.dispose()
    return runs, steps, readings, events


def _position_um(rig: Any) -> float:
    return rig.context.worker.call(rig.context.devices.stage.position_um)


def _stop_after_step(RE: Any, step_index: int, action: str) -> Any:
    """A callback that, once step ``step_index`` is emitted, asks the RunEngine to stop/abort/pause
    from another thread (the RunEngine's own calls may not come from its event loop)."""
    names: dict[str, str] = {}

    def callback(name: str, doc: dict[str, Any]) -> None:
        if name == "descriptor":
            names[doc["uid"]] = doc["name"]
        elif name == "event" and names.get(doc["descriptor"]) == "primary" and doc["data"]["step_index"] == step_index:
            target = {"stop": RE.engine.stop, "abort": RE.engine.abort,
                      "pause": RE.engine.request_pause}[action]
            threading.Thread(target=target, daemon=True).start()

    return callback


@pytest.mark.slow
def test_a_fill_plan_stores_one_run_equal_to_its_documents(RE, sim_rig, db_url):
    writer = StoreWriter(db_url)
    RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **FILL), writer)
    writer.close()

    for name, doc in RE.docs:  # every document, against event-model's own schema
        schema_validators[DocumentNames[name]].validate(doc)
    kinds = [n for n, _ in RE.docs]
    assert kinds[0] == "start" and kinds[-1] == "stop" and kinds.count("start") == 1
    stop = RE.docs[-1][1]
    assert stop["exit_status"] == "success"

    steps, readings = _events(RE.docs, "primary"), _events(RE.docs, "readings")
    (outcome,) = _events(RE.docs, "outcome")
    assert outcome == {"status": "completed", "reason": "4 step(s) done as planned", "plate_left": ""}
    assert [s["step_index"] for s in steps] == [0, 1, 2, 3]
    assert [s["plate_position_um"] for s in steps] == pytest.approx([-30, -60, -90, -120], abs=PLATE_AT_START_UM)

    runs, rows, stored_readings, events = _stored(db_url)
    (run,) = runs
    assert (run.status, run.status_reason, run.client_id) == ("completed", outcome["reason"], RE.docs[0][1]["uid"])
    assert (run.mass_total_g, run.lower_um, run.steps_planned, run.taps_per_step) == (120.0, 30.0, 4, 5)
    for row, event in zip(rows, steps, strict=True):
        assert {k: getattr(row, k) for k in event} == pytest.approx(event)
    keys = RE.docs[0][1]["silolab"]["keys"]
    assert [(r.t_s, r.mass_g, r.stable, r.phase, -1 if r.step_index is None else r.step_index)
            for r in stored_readings] == [(e["t_s"], e[keys["mass_g"]], e[keys["stable"]], e["phase"], e["step_index"])
                                          for e in readings]
    assert {r.phase for r in stored_readings} == {"bare", "pour", "baseline", "relax"}
    assert [(e.kind, e.detail) for e in events] == [("status", "running: started"),
                                                    ("status", f"completed: {outcome['reason']}")]
    # the plate went back to where the fill started
    assert _position_um(sim_rig) == pytest.approx(sim_rig.stage.home_um, abs=PLATE_AT_START_UM)

    # idempotent per run uid: the same documents again, to this writer or another, store nothing more
    again = StoreWriter(db_url)
    for name, doc in RE.docs:
        again(name, doc)
    again.close()
    assert len(_stored(db_url)[0]) == 1 and len(_stored(db_url)[1]) == 4


@pytest.mark.slow
def test_the_plan_acquires_what_daq_s_procedure_acquires(RE, sim_rig, db_url, tmp_path):
    # The same scene and seed through run_fill (daq run's procedure): the same densities, and M_e
    # equal within the simulated balance's noise (the two send a few different exchanges, so the
    # simulated clock, and with it the noise, drifts apart by milliseconds).
    import simulator

    RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **FILL))
    plan_steps = _events(RE.docs, "primary")

    rig = simulator.open_rig("bluesky-reference", scene="paper", seed=1)
    try:
        bench = open_sim_bench(rig)
        engine = make_engine(f"sqlite:///{tmp_path / 'reference.db'}")
        plan = FillPlan(mass_total_g=120.0, taps_per_step=5, lower_um=30.0, steps=4,
                        diameter_cm=rig.scene.rig.diameter_cm, metadata=sim_fill_metadata(rig))
        result = run_fill(plan, bench.devices, RunWriter(engine, heartbeat_interval_s=0), clock=bench.clock,
                          operator=bench.operator, stop=StopToken())
        bench.devices.close()
        engine.dispose()
    finally:
        simulator.close_rig("bluesky-reference")
    assert result.status.value == "completed" and len(result.steps) == len(plan_steps) == 4
    for ours, theirs in zip(plan_steps, result.steps, strict=True):
        assert ours["density_g_cm3"] == pytest.approx(theirs.density_g_cm3, abs=2e-3)
        assert ours["mass_apparent_g"] == pytest.approx(theirs.mass_apparent_g, abs=0.05)
        assert ours["plate_position_um"] == pytest.approx(theirs.plate_position_um, abs=PLATE_AT_START_UM)


@pytest.mark.slow
def test_a_runengine_stop_mid_fill_returns_the_plate_and_keeps_the_steps(RE, sim_rig, db_url):
    from bluesky.utils import RunEngineInterrupted

    writer = StoreWriter(db_url)
    with pytest.raises(RunEngineInterrupted):  # how the RunEngine returns from any stop asked from outside
        RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **{**FILL, "steps": 8}), writer,
           _stop_after_step(RE, 1, "stop"))
    writer.close()
    for name, doc in RE.docs:
        schema_validators[DocumentNames[name]].validate(doc)
    assert RE.docs[-1][1]["exit_status"] == "success"
    (outcome,) = _events(RE.docs, "outcome")
    assert outcome["status"] == "aborted" and outcome["plate_left"] == ""
    assert _position_um(sim_rig) == pytest.approx(sim_rig.stage.home_um, abs=PLATE_AT_START_UM)

    (run,), steps, _, events = _stored(db_url)
    assert run.status == "aborted" and "RE.stop" in run.status_reason
    assert 2 <= len(steps) < 8
    assert PLATE_NOT_RETURNED not in [e.kind for e in events]


@pytest.mark.slow
@pytest.mark.parametrize("action", ["abort", "pause"])
def test_an_abort_or_pause_mid_fill_stops_the_plate_where_it_is_and_records_it(RE, sim_rig, db_url, action):
    # As Ctrl-C in daq run: the stage is stopped, nothing moves it back, and the store says where the
    # plate is, so that the next daq run on this rig asks for it to be checked.
    from bluesky.utils import FailedPause, RequestAbort, RunEngineInterrupted

    writer = StoreWriter(db_url)
    with pytest.raises((RunEngineInterrupted, RequestAbort, FailedPause)):
        RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **{**FILL, "steps": 8}), writer,
           _stop_after_step(RE, 1, action))
    writer.close()
    assert RE.docs[-1][0] == "stop" and RE.docs[-1][1]["exit_status"] == "abort"
    for name, doc in RE.docs:
        schema_validators[DocumentNames[name]].validate(doc)
    steps = _events(RE.docs, "primary")
    where = _position_um(sim_rig)
    assert where - sim_rig.stage.home_um == pytest.approx(steps[-1]["plate_position_um"], abs=PLATE_AT_START_UM)
    assert where < sim_rig.stage.home_um - 30 + PLATE_AT_START_UM

    (run,), rows, _, events = _stored(db_url)
    assert run.status == "aborted" and len(rows) == len(steps)
    (left,) = [e for e in events if e.kind == PLATE_NOT_RETURNED]
    engine = make_engine(db_url)
    try:
        found = unchecked_plate(engine, "sim-paper")  # the rig name daq run --sim paper uses too
    finally:
        engine.dispose()
    assert found is not None and found.plate.offset_um == pytest.approx(where - sim_rig.stage.home_um, abs=0.01)
    assert left.detail == found.plate.detail()

    # as daq run: the next fill on this rig is refused until the plate is said to be checked
    from daq.bluesky import PlateNotChecked

    writer = StoreWriter(db_url)
    RE.docs.clear()
    with pytest.raises(PlateNotChecked, match="plate_checked=True"):
        RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **FILL), writer)
    assert _position_um(sim_rig) == pytest.approx(where, abs=0.01)  # nothing moved
    assert [n for n, _ in RE.docs] == ["start", "stop"] and len(_stored(db_url)[0]) == 1
    if action == "abort":  # once is enough: acknowledged, the fill runs and the store records the check
        RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, **{**FILL, "steps": 1}, plate_checked=True),
           writer)
        runs, _, _, events = _stored(db_url)
        assert [r.status for r in runs] == ["aborted", "completed"]
        (checked,) = [e for e in events if e.kind == "plate_checked"]
        assert checked.run_id == runs[1].id and f'"run_id": {runs[0].id}' in checked.detail
    writer.close()


def test_bad_fill_values_are_refused_before_any_document(RE, sim_rig):
    with pytest.raises(PlanError, match="lower_um"):
        fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, mass_total_g=120.0, taps=5, lower_um=0.0)
    with pytest.raises(PlanError, match="taps"):
        fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, mass_total_g=120.0, taps=500, lower_um=30.0)
    with pytest.raises(ValueError, match="one rig"):
        fill_plan(sim_rig.balance, sim_rig.stage, object(), mass_total_g=120.0, taps=5, lower_um=30.0)
    assert RE.docs == []


@pytest.mark.slow
def test_daq_runs_lists_plan_runs_and_the_service_fits_them(RE, sim_rig, db_url, capsys):
    from daq.cli import main

    writer = StoreWriter(db_url)
    for mass_g in (60.0, 120.0):
        RE(fill_plan(sim_rig.balance, sim_rig.stage, sim_rig.tapper, mass_total_g=mass_g, taps=5, lower_um=30.0,
                     steps=3), writer)
    writer.close()
    assert main(["runs", "--json", "--db", db_url]) == 0  # the JSON rows: no column positions to guess
    listed = json.loads(capsys.readouterr().out)
    assert [(row["id"], row["status"], row["rig"]) for row in listed] == [(2, "completed", "sim-paper"),
                                                                         (1, "completed", "sim-paper")]

    from tests.test_service.conftest import make_client

    with make_client(db_url) as client:
        ensemble = client.get("/ensemble")
        fits = client.get("/fits", params={"models": "janssen"})
    assert ensemble.status_code == 200 and fits.status_code == 200, (ensemble.text, fits.text)
    points = ensemble.json()["points"]
    assert [(p["mass_total_g"], p["run_ids"]) for p in points] == [(60.0, [1]), (120.0, [2])]
    (janssen,) = fits.json()["fits"]
    # a Janssen column saturates: M_inf lies between the heavier fill's M_e and what was poured
    assert janssen["success"] and points[1]["mass_apparent_g"] < janssen["m_inf_g"] < 120.0
