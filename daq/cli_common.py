"""Pieces every ``daq`` subcommand shares: exit codes, the usage error, unit-aware arguments."""

from __future__ import annotations

import argparse
from typing import Callable

from .units import UnitError, parse_quantity

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit code 2."""


def quantity(dimension: str, name: str, bare_unit: str | None = None) -> Callable[[str], float]:
    """Return an argparse ``type=`` that parses a quantity into the canonical unit."""

    def parse(text: str) -> float:
        try:
            return parse_quantity(text, dimension, name=name, bare_unit=bare_unit)
        except UnitError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse
