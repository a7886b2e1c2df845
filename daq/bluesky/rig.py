"""``open_rig``: a rig's balance, stage and tapper as connected ophyd-async devices.

The drivers are opened exactly as ``daq run`` opens them (``daq.rig.bench.open_bench`` and
``open_sim_bench``): identities recorded, the tare cleared, the stage homed or unlocked only
when asked (a simulated stage, which boots in Alarm, is homed), the per-move limit given to the
stage driver.  A simulated rig (``sim=SCENE``) is served by the simulator through ``sim://``
ports, on simulated time unless ``realtime``; its operator pours through the simulator.  A
real rig's operator is asked at the terminal (``assume_yes``: not asked, as ``daq run --yes``).

The devices connect in the RunEngine's event loop, so a ``RunEngine`` must exist first.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bluesky.run_engine import call_in_bluesky_event_loop, get_bluesky_event_loop

from daq.bluesky.context import RigContext
from daq.bluesky.devices import Balance, PlateStage, Tapper
from daq.bluesky.worker import RigWorker
from daq.interfaces import Operator
from daq.procedure.devices import Bench
from daq.procedure.plan import FillMetadata, RigLimits
from daq.rig.bench import open_bench, open_sim_bench, sim_fill_metadata
from daq.rig.operators import BenchOperator

DEFAULT_DIAMETER_CM = 3.8  # as daq run on a real rig without --diameter
_names = itertools.count(1)


@dataclass
class SiloRig:
    """An open rig: its three devices (``balance``, ``stage``, ``tapper``) and ``close()``."""

    balance: Balance
    stage: PlateStage
    tapper: Tapper
    context: RigContext
    _close_sim: Any = None

    def close(self) -> None:
        """Let the driver call in progress finish, close the ports (and the simulated rig)."""
        try:
            self.context.worker.close()
        finally:
            try:
                self.context.devices.close()
            finally:
                if self._close_sim is not None:
                    self._close_sim()

    def __enter__(self) -> SiloRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_rig(rig: str | None = None, *, sim: str | None = None, seed: int | None = None,
             balance: str | None = None, stepper: str | None = None, tapper: str | None = None,
             rig_name: str | None = None, realtime: bool = False, home: bool = False, unlock: bool = False,
             diameter_cm: float | None = None, max_move_um: float = 200.0, max_travel_um: float = 3000.0,
             operator: Operator | None = None, assume_yes: bool = False, timeout_s: float = 30.0) -> SiloRig:
    """Open a rig and return its devices, connected: ``rig=NAME`` (a profile), ``sim=SCENE``, or three URLs.

    Parameters
    ----------
    rig : str, optional
        A rig profile (``daq rig add``); a profile of three ``sim://`` URLs opens that simulated rig.
    sim : str, optional
        A simulated rig: a built-in scene name or a scene TOML file; ``seed`` its random seed (0).
    balance, stepper, tapper : str, optional
        Device ports or pyserial URLs (all three, for a real rig without a profile; they override
        a profile's).
    rig_name : str, optional
        The rig name runs are stored under (default: the profile's, ``sim-SCENE``, or ``bench1``).
    home, unlock : bool
        Home (``$H``, a motion: empty tube) or unlock (``$X``) a stepper that boots in Alarm.
    diameter_cm, max_move_um, max_travel_um
        The tube diameter (a simulated rig uses its scene's) and the stage's safety limits.
    operator : Operator, optional
        Who pours (default: the simulator, or the person at the terminal).
    timeout_s : float
        Longest wait for the devices to connect in the RunEngine's loop.

    Raises ``ValueError`` (one line) for a bad choice of rig, and the drivers' errors
    (``PortError``, ``DeviceError``...) for a rig that does not answer, with every port closed.
    """
    loop = get_bluesky_event_loop()
    if loop is None or not loop.is_running():
        raise ValueError("open_rig: no RunEngine event loop is running; create the RunEngine first "
                         "(the devices connect in its loop)")
    limits = RigLimits(max_move_um=max_move_um, max_travel_um=max_travel_um)
    urls = {"balance": balance, "stepper": stepper, "tapper": tapper}
    profile_record: dict[str, Any] | None = None
    phi_w_deg = None
    if rig is not None:
        chosen, profile_record = _profile(rig)
        rig_name = rig_name or chosen.name
        diameter_cm = diameter_cm if diameter_cm is not None else chosen.diameter_cm
        phi_w_deg = chosen.phi_w_deg
        if chosen.is_simulated and not any(urls.values()):
            sim, seed, realtime = _sim_from_profile(chosen, seed, realtime)
        else:
            urls = {device: url or getattr(chosen, device) for device, url in urls.items()}
    if sim is not None:
        if any(urls.values()):
            raise ValueError("open_rig: give either sim=SCENE or the device URLs (balance/stepper/tapper), not both")
        opened = _open_sim(sim, 0 if seed is None else seed, realtime, limits, diameter_cm,
                           rig_name or f"sim-{Path(sim).stem}")
    else:
        missing = [device for device, url in urls.items() if not url]
        if missing:
            raise ValueError(f"open_rig: a real rig needs {', '.join(missing)} (URLs), or rig=NAME, or sim=SCENE")
        if seed is not None or realtime:
            raise ValueError("open_rig: seed and realtime only apply to a simulated rig (sim=SCENE)")
        bench = open_bench({k: str(v) for k, v in urls.items()}, rig_name=rig_name or "bench1",
                           operator=operator or BenchOperator(assume_yes=assume_yes), home=home, unlock=unlock,
                           max_move_um=limits.max_move_um)
        metadata = FillMetadata(phi_w_deg=phi_w_deg)
        opened = (bench, DEFAULT_DIAMETER_CM if diameter_cm is None else diameter_cm, metadata,
                  {"urls": {k: str(v) for k, v in urls.items()}}, None)
    bench, diameter, metadata, config, close_sim = opened
    if profile_record is not None:
        config["rig_profile"] = profile_record
    worker = RigWorker(bench.devices.rig_name)
    context = RigContext(devices=bench.devices, clock=bench.clock, operator=operator or bench.operator,
                         worker=worker, diameter_cm=diameter, limits=limits, metadata=metadata, config=config)
    silo = SiloRig(Balance(context, name="balance"), PlateStage(context, name="stage"), Tapper(context, name="tapper"),
                   context, close_sim)
    try:
        call_in_bluesky_event_loop(_connect(silo), timeout=timeout_s)
    except BaseException:
        silo.close()
        raise
    return silo


async def _connect(silo: SiloRig) -> None:
    for device in (silo.balance, silo.stage, silo.tapper):
        await device.connect()


def _open_sim(scene: str, seed: int, realtime: bool, limits: RigLimits, diameter_cm: float | None,
              rig_name: str) -> tuple[Bench, float, FillMetadata, dict[str, Any], Any]:
    import simulator  # lazily: only a simulated rig loads the simulator (and the models behind it)

    name = f"bluesky-{os.getpid()}-{next(_names)}"
    sim_rig = simulator.open_rig(name, scene=scene, seed=seed, realtime=realtime)
    try:
        scene_diameter_cm = float(sim_rig.scene.rig.diameter_cm)
        if diameter_cm is not None and abs(diameter_cm - scene_diameter_cm) > 1e-9:
            raise ValueError(f"open_rig: diameter_cm={diameter_cm:g} disagrees with scene {scene!r} "
                             f"({scene_diameter_cm:g} cm); leave it out for a simulated rig")
        bench = open_sim_bench(sim_rig, max_move_um=limits.max_move_um)
    except BaseException:
        simulator.close_rig(name)
        raise
    bench.devices.rig_name = rig_name
    config = {"sim": {"scene": scene, "seed": seed, "realtime": realtime, "urls": sim_rig.urls}}
    return bench, scene_diameter_cm, sim_fill_metadata(sim_rig), config, lambda: simulator.close_rig(name)


def _profile(name: str) -> tuple[Any, dict[str, Any]]:
    from daq.rig import profile

    path = profile.rig_file_path()
    try:
        chosen = profile.load(path).get(name)
    except profile.ProfileError as exc:
        raise ValueError(f"open_rig: {exc}") from None
    return chosen, {"name": chosen.name, "file": str(path), **chosen.settings()}


def _sim_from_profile(chosen: Any, seed: int | None, realtime: bool) -> tuple[str, int | None, bool]:
    """A profile of three sim:// URLs names one simulated rig: its scene, seed and clock."""
    from simulator import DEVICES, SimUrlError, parse_rig_urls

    try:
        first = parse_rig_urls({d: getattr(chosen, d) for d in DEVICES})
    except SimUrlError as exc:
        raise ValueError(f"open_rig: rig {chosen.name!r}: {exc}") from None
    return first.scene or "ideal", seed if seed is not None else first.seed, realtime or bool(first.realtime)
