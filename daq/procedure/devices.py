"""The rig as the procedure sees it: three connected devices typed with ``daq.interfaces``.

``daq.rig.bench.open_bench`` builds these from a rig's URLs; the procedure (``run_fill``,
``run_campaign``) only calls the members of ``daq.interfaces``' protocols on them, so it never
knows which driver, port or simulator is behind a device.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from daq.interfaces import Clock, MassSensor, Operator, Stage, TapperGauge


@dataclass
class Devices:
    """The three connected drivers of one rig, their identities and the stage's home position.

    Typed with the procedure's protocols (``daq.interfaces``): ``open_bench`` puts the MT-SICS,
    GRBL and TAPR/1 drivers here, and any driver with the same members can stand in.
    """

    balance: MassSensor
    stage: Stage
    tapper: TapperGauge
    rig_name: str
    is_simulated: bool = False
    identities: dict[str, Any] = field(default_factory=dict)
    home_um: float = 0.0  # stage position at connect: every completed fill returns here
    may_home: bool = False  # re-home a stage found in Alarm before a fill (opened with home=True)
    may_unlock: bool = False  # or unlock it ($X) after a reset (opened with unlock=True)

    def link_retries(self) -> dict[str, int]:
        """Return the link faults each driver recovered from by a resend or a check."""
        return {"balance": self.balance.link_stats.recovered, "stepper": self.stage.link_stats.recovered,
                "tapper": self.tapper.link_stats.recovered}

    def traffic_error(self) -> str | None:
        """Return why the raw traffic log stopped being written on some device's link, if it did."""
        for driver in (self.balance, self.stage, self.tapper):
            if driver.channel.traffic_error:
                return driver.channel.traffic_error
        return None

    def close(self) -> None:
        """Close the three ports."""
        for driver in (self.balance, self.stage, self.tapper):
            driver.close()


@dataclass
class Bench:
    """What ``run_fill`` needs besides the plan and the writer."""

    devices: Devices
    clock: Clock
    operator: Operator
