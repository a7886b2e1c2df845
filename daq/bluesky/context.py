"""What the three devices of one rig share: the drivers, the clock, the operator, the limits."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from daq.bluesky.worker import RigWorker
from daq.interfaces import Clock, Operator
from daq.procedure.devices import Devices
from daq.procedure.plan import FillMetadata, RigLimits


@dataclass
class RigContext:
    """One open rig: its connected drivers (``daq.procedure.devices.Devices``) and what a fill needs besides.

    ``config`` is stored with every fill run on it (the simulated scene and seed, or the URLs and
    the rig profile), as ``daq run`` stores it.
    """

    devices: Devices
    clock: Clock
    operator: Operator
    worker: RigWorker
    diameter_cm: float
    limits: RigLimits
    metadata: FillMetadata = field(default_factory=FillMetadata)
    config: dict[str, Any] = field(default_factory=dict)
