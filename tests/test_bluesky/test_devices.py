"""The rig's devices under stock Bluesky plans (``bp.scan``, ``bp.count``), and their safety limits.

References: the positions a scan asks for, the units each quantity has, bluesky's own protocol
checks, and the rig's limits as configured; never values computed by the devices themselves.
"""

from __future__ import annotations

import pytest

from tests.test_bluesky.conftest import requires_extra

requires_extra()  # the whole module is skipped, saying why, without the bluesky extra

import bluesky.plan_stubs as bps  # noqa: E402
import bluesky.plans as bp  # noqa: E402
from bluesky.protocols import Locatable, Movable, Readable, Stoppable, Triggerable, check_supports  # noqa: E402
from bluesky.run_engine import call_in_bluesky_event_loop  # noqa: E402
from event_model import DocumentNames, schema_validators  # noqa: E402

from daq.errors import SafetyLimitError  # noqa: E402
from daq.procedure.fill import PLATE_AT_START_UM  # noqa: E402


def _descriptor(docs):
    (descriptor,) = [d for n, d in docs if n == "descriptor"]
    return descriptor


def test_the_devices_pass_bluesky_s_protocol_checks(sim_rig):
    for protocol in (Readable, Triggerable):
        check_supports(sim_rig.balance, protocol)
    for protocol in (Readable, Movable, Locatable, Stoppable):
        check_supports(sim_rig.stage, protocol)
    for protocol in (Readable, Movable, Stoppable):
        check_supports(sim_rig.tapper, protocol)


@pytest.mark.slow
def test_a_stock_scan_moves_the_stage_and_reads_the_balance_with_units(RE, sim_rig):
    home = sim_rig.stage.home_um
    RE(bp.scan([sim_rig.balance], sim_rig.stage, home, home - 90, 4))
    for name, doc in RE.docs:
        schema_validators[DocumentNames[name]].validate(doc)
    keys = _descriptor(RE.docs)["data_keys"]
    assert (keys["stage"]["units"], keys["balance-mass"]["units"]) == ("um", "g")
    events = [d["data"] for n, d in RE.docs if n == "event"]
    # each event holds where the stage was asked to go (a fresh controller report, not a cached value)
    assert [e["stage"] for e in events] == pytest.approx([home, home - 30, home - 60, home - 90],
                                                         abs=PLATE_AT_START_UM)
    assert all(abs(e["balance-mass"]) < 5.0 for e in events)  # the bare plate of the simulated rig
    assert RE.docs[-1][1]["exit_status"] == "success"


@pytest.mark.slow
def test_a_stock_count_reads_the_balance_and_the_gauge_of_a_poured_column(RE, sim_rig):
    sim_rig.context.operator.prepare_fill(120.0, 0.0)
    RE(bp.count([sim_rig.balance, sim_rig.tapper], num=3))
    for name, doc in RE.docs:
        schema_validators[DocumentNames[name]].validate(doc)
    keys = _descriptor(RE.docs)["data_keys"]
    assert (keys["balance-mass"]["units"], keys["tapper-height"]["units"], keys["tapper-taps"]["units"]) == \
        ("g", "mm", "taps")
    events = [d["data"] for n, d in RE.docs if n == "event"]
    assert len(events) == 3
    # a loose 120 g column in a 3.8 cm tube: H = M_t / (rho pi R^2), rho between 1.4 and 1.7 g/cm3
    area_cm2 = 3.14159 * 1.9**2
    assert all(120.0 / (1.7 * area_cm2) * 10 < e["tapper-height"] < 120.0 / (1.4 * area_cm2) * 10 for e in events)
    # the plate carries part of the column (walls carry the rest), never more than all of it
    assert all(0.1 * 120.0 < e["balance-mass"] <= 120.5 for e in events)


@pytest.mark.parametrize("offset_um", [-3010.0, 10.0])
def test_the_stage_refuses_a_target_outside_its_travel_before_anything_moves(RE, sim_rig, offset_um):
    home = sim_rig.stage.home_um

    async def move() -> None:
        await sim_rig.stage.set(home + offset_um)

    with pytest.raises(SafetyLimitError, match=r"outside \[.*\] um"):
        call_in_bluesky_event_loop(move(), timeout=30)
    assert sim_rig.context.worker.call(sim_rig.context.devices.stage.position_um) == pytest.approx(home, abs=0.01)


def test_a_plan_that_asks_the_stage_past_its_limit_fails_and_leaves_it_still(RE, sim_rig):
    home = sim_rig.stage.home_um
    with pytest.raises(Exception) as raised:
        RE(bps.mv(sim_rig.stage, home - 5000.0))
    assert "max_travel_um" in str(raised.value) or "max_travel_um" in repr(raised.value.__cause__)
    assert sim_rig.context.worker.call(sim_rig.context.devices.stage.position_um) == pytest.approx(home, abs=0.01)


def test_the_tapper_taps_as_a_settable_count(RE, sim_rig):
    sim_rig.context.operator.prepare_fill(120.0, 0.0)
    RE(bps.mv(sim_rig.tapper, 3))
    taps = call_in_bluesky_event_loop(sim_rig.tapper.taps.get_value(), timeout=30)
    counted = sim_rig.context.worker.call(sim_rig.context.devices.tapper.tap_count)
    assert taps == 3 and counted >= 3  # the controller's own counter saw them
