"""Open a rig's three devices in one call, for the CLI and for campaigns (``daq demo``).

A rig is a balance (MT-SICS), a stage (GRBL) and a tapper/gauge (TAPR/1), each behind a
URL.  ``open_bench(urls, ...)`` opens and connects all three and records their identities;
``open_sim_bench(rig)`` does the same for a simulated rig (an object from
``simulator.open_rig``: this module never imports the simulator, the caller does) and brings
the rig's simulated clock and an operator that pours through ``rig.pour``::

    import simulator
    from daq.rig.bench import open_sim_bench
    from daq.procedure.fill import run_fill

    rig = simulator.open_rig("demo", scene="paper", seed=1)
    bench = open_sim_bench(rig)
    plan = FillPlan(mass_total_g=120.0, diameter_cm=rig.scene.rig.diameter_cm, metadata=sim_fill_metadata(rig))
    result = run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator)
"""

from __future__ import annotations

import logging
from typing import Any
from urllib.parse import urlsplit

from daq.errors import DaqError
from daq.instruments.balance.driver import MtSicsBalance
from daq.instruments.stepper.driver import GrblStepper
from daq.instruments.tapper.driver import TaprTapper
from daq.instruments.transport import TrafficHook
from daq.interfaces import Clock, Operator
from daq.procedure.clock import WallClock
from daq.procedure.devices import Bench, Devices
from daq.procedure.plan import FillMetadata
from daq.rig.operators import BenchOperator, SimOperator

log = logging.getLogger(__name__)

DEVICE_NAMES = ("balance", "stepper", "tapper")


def sim_fill_metadata(rig: Any, **overrides: Any) -> FillMetadata:
    """Return what a simulated rig's scene says about its beads and wall, as fill metadata.

    A real lab measures these separately (bead material, size, wall friction) and records
    them with every run; a simulated rig knows them from its scene.  ``overrides`` (any
    ``FillMetadata`` field) win over the scene.
    """
    spec = rig.scene.rig
    scene_values = {"bead_type": f"simulated beads (scene {rig.scene.name!r})",
                    "bead_density_g_cm3": spec.grain_density_g_cm3, "bead_diameter_mm": spec.grain_diameter_mm,
                    "phi_w_deg": spec.phi_w_deg}
    given = {key: value for key, value in overrides.items() if value is not None}
    return FillMetadata(**{**scene_values, **given})


def open_bench(urls: dict[str, str], *, rig_name: str, clock: Clock | None = None, operator: Operator | None = None,
               is_simulated: bool = False, home: bool = False, unlock: bool = False, feed_mm_min: float = 6.0,
               max_move_um: float = 200.0, traffic: TrafficHook | None = None) -> Bench:
    """Open and connect the balance, stepper and tapper at ``urls`` (keys ``DEVICE_NAMES``).

    ``home`` runs the stepper's homing cycle if it boots in Alarm (a motion: the tube should
    be empty); ``unlock`` unlocks it instead (``$X``), for a stage whose position is known.

    If any device fails to connect, the ports already opened are closed and the error is
    raised (``PortError``, ``DeviceError``, ``DeviceTimeout``...).
    """
    missing = [name for name in DEVICE_NAMES if not urls.get(name)]
    if missing:
        raise ValueError(f"no URL for {', '.join(missing)}")
    clock = clock or WallClock()
    opened: list[Any] = []
    try:
        balance = MtSicsBalance.open(urls["balance"], traffic=traffic)
        opened.append(balance)
        stage = GrblStepper.open(urls["stepper"], clock=clock, traffic=traffic, feed_mm_min=feed_mm_min,
                                 max_move_um=max_move_um)
        opened.append(stage)
        tapper = TaprTapper.open(urls["tapper"], clock=clock, traffic=traffic)
        opened.append(tapper)
        identities = {"balance": balance.identify(), "stepper": stage.connect(home=home, unlock=unlock),
                      "tapper": tapper.connect(), "urls": dict(urls)}
        balance.clear_tare()  # a tare left on the balance (by hand, by another program) would hide a load
        devices = Devices(balance, stage, tapper, rig_name=rig_name, is_simulated=is_simulated,
                          identities=identities, home_um=stage.position_um(), may_home=home,
                          may_unlock=unlock)
    except (DaqError, ValueError):
        for driver in opened:
            driver.close()
        raise
    return Bench(devices=devices, clock=clock, operator=operator or BenchOperator())


def open_sim_bench(rig: Any, *, feed_mm_min: float = 6.0, max_move_um: float = 200.0,
                   traffic: TrafficHook | None = None) -> Bench:
    """Open a simulated rig's three devices (its ``rig.urls``), with its clock and a pouring operator.

    The simulated stepper boots in Alarm like a GRBL with homing enabled; it is homed.
    """
    name = urlsplit(rig.urls["balance"]).netloc or "sim"
    return open_bench(rig.urls, rig_name=f"sim:{name}", clock=rig.clock, operator=SimOperator(rig),
                      is_simulated=True, home=True, feed_mm_min=feed_mm_min, max_move_um=max_move_um,
                      traffic=traffic)
