"""The rig in Bluesky plans: ophyd-async devices over the drivers, the fill as a plan, a store callback.

An optional extra (``pip install -e '.[bluesky]'``): nothing else in silolab imports this package,
so ``daq`` and the service never load Bluesky.  See docs/guide/bluesky.md::

    from bluesky import RunEngine
    from daq.bluesky import StoreWriter, fill_plan, open_rig

    RE = RunEngine({})                       # first: the devices connect in its event loop
    rig = open_rig(sim="paper", seed=1)
    RE.subscribe(StoreWriter("sqlite:///silolab.db"))
    RE(fill_plan(rig.balance, rig.stage, rig.tapper, mass_total_g=120.0, taps=5, lower_um=30.0, steps=10))
    rig.close()
"""

from daq.bluesky.devices import Balance, PlateStage, Tapper
from daq.bluesky.fill import fill_plan
from daq.bluesky.rig import SiloRig, open_rig
from daq.bluesky.store import PlateNotChecked, StoreWriter

__all__ = ["Balance", "PlateNotChecked", "PlateStage", "SiloRig", "StoreWriter", "Tapper", "fill_plan", "open_rig"]
