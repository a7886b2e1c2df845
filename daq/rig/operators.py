"""Who pours a fill: the person at a real bench (``BenchOperator``) or a simulated rig (``SimOperator``).

Both implement ``daq.interfaces.Operator``; the procedure asks it to empty the tube and to pour.
"""

from __future__ import annotations

import sys
from typing import Any, TextIO


class SimOperator:
    """The operator of a simulated rig: pours with ``rig.pour(mass_total_g, overload_g)``."""

    def __init__(self, rig: Any) -> None:
        self.rig = rig

    def empty_tube(self) -> None:
        """Empty the simulated tube."""
        self.rig.pour(0.0, 0.0)

    def prepare_fill(self, mass_total_g: float, overload_g: float) -> None:
        """Pour a fresh fill into the simulated tube."""
        self.rig.pour(mass_total_g, overload_g)


class BenchOperator:
    """The person at a real rig: asked to pour, and to press Enter when done.

    With ``assume_yes`` nobody is asked (the fill is assumed ready, e.g. poured by a robot
    or before the command was started).
    """

    def __init__(self, *, assume_yes: bool = False, stream: TextIO | None = None, read=input) -> None:
        self.assume_yes, self.stream, self.read = assume_yes, stream or sys.stderr, read

    def empty_tube(self) -> None:
        """Ask for the tube to be emptied (the balance is zeroed next), unless ``assume_yes``."""
        self._ask("Empty the tube and take any piston off (the balance is zeroed next), then press Enter: ",
                  "daq: assuming the tube is empty (the plate must read bare to be zeroed)")

    def prepare_fill(self, mass_total_g: float, overload_g: float) -> None:
        """Ask for the fill; with ``assume_yes``, say "pour now" (the procedure waits for the load)."""
        overload = f", put the {overload_g:g} g overload piston on top" if overload_g else ""
        self._ask(f"Pour {mass_total_g:g} g of beads loosely{overload}, then press Enter: ",
                  f"daq: plate zeroed bare; pour {mass_total_g:g} g now{overload} "
                  "(waiting for the fill to show on the balance)")

    def _ask(self, question: str, assumed: str) -> None:
        if self.assume_yes:
            print(assumed, file=self.stream, flush=True)
            return
        print(question, end="", file=self.stream, flush=True)
        self.read()
