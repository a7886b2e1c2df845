"""Pieces every ``daq`` subcommand shares: exit codes, the usage error, unit-aware arguments."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from daq.cli.units import UnitError, parse_quantity

EXIT_OK, EXIT_FAILURE, EXIT_USAGE = 0, 1, 2


class UsageError(Exception):
    """Bad command-line input: reported in one line, exit code 2."""


class PlateNotChecked(UsageError):
    """``daq run`` refused: an earlier run left the plate lowered and nobody has said it was checked.

    ``plate_left`` is that run's id and where the plate was left, for ``--json``'s ``plate_left``.
    """

    def __init__(self, message: str, plate_left: dict[str, object]) -> None:
        super().__init__(message)
        self.plate_left = plate_left


def quantity(dimension: str, name: str, bare_unit: str | None = None) -> Callable[[str], float]:
    """Return an argparse ``type=`` that parses a quantity into the canonical unit."""

    def parse(text: str) -> float:
        try:
            return parse_quantity(text, dimension, name=name, bare_unit=bare_unit)
        except UnitError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def open_store(db: str | None, *, read_only: bool | None = None, must_exist: bool = False,
               check: bool = False, create: bool = True):
    """Return an engine for ``--db`` / $SILOLAB_DB / ./silolab.db, ready to use.

    ``read_only`` None: a write-protected SQLite file (an archived copy) is opened read-only,
    anything else for writing, with its tables created unless ``create`` is False (then a
    database without them is refused); ``read_only`` False refuses a write-protected file.
    A wrong URL or a missing driver is a usage error (exit 2); a store that cannot be opened,
    is damaged or is another program's database raises ``StoreError`` (one line, exit 1).
    Neither creates a file.
    """
    from daq.store.engine import is_read_only_file, make_engine, resolve_db_url, sqlite_path
    from daq.store.errors import StoreReadOnly, StoreUrlError

    url = resolve_db_url(db)
    path = sqlite_path(url)
    protected = path is not None and is_read_only_file(path)
    if read_only is None:
        read_only = protected
    elif not read_only and protected:  # root could write anyway: the mode bits are the archive's label
        raise StoreReadOnly(f"the database {path} is write-protected (no write permission: an archived copy?); "
                            "nothing was written. Make it writable (chmod u+w) to write to it")
    try:
        return make_engine(url, read_only=read_only, must_exist=must_exist, check=check, create=create)
    except StoreUrlError as exc:
        raise UsageError(f"--db: {exc}") from None


def check_store_url(db: str | None) -> str:
    """Return the resolved URL after checking it names a usable store (nothing opened or created)."""
    from daq.store.engine import check_url, resolve_db_url
    from daq.store.errors import StoreUrlError

    url = resolve_db_url(db)
    try:
        check_url(url)
    except StoreUrlError as exc:
        raise UsageError(f"--db: {exc}") from None
    return url


def integer(name: str, low: int, high: int, unit: str) -> Callable[[str], int]:
    """Return an argparse ``type=`` for an integer in ``[low, high]``, naming range and unit."""

    def parse(text: str) -> int:
        of_unit = f" of {unit}" if unit else ""
        allowed = f"[{low}, {high}]{' ' + unit if unit else ''}"
        try:
            value: int | None = int(text)
        except ValueError:
            value = _integral(text)  # 1e9 is a whole number written as a float: judged by its range
        if value is None:  # a count names its range; an id (no unit) is any positive number
            raise argparse.ArgumentTypeError(f"{name}={text!r} is not a whole number{of_unit}"
                                             + (f" (allowed: {allowed})" if unit else ""))
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{name}={text if text.strip() != str(value) else value} is outside "
                                             f"{allowed}")
        return value

    return parse


def _integral(text: str) -> int | None:
    """``text`` as an int if it is a finite whole number in float notation (``1e9``, ``5.0``), else None."""
    try:
        number = float(text)
    except ValueError:
        return None
    return int(number) if math.isfinite(number) and number == int(number) else None


def integer_list(name: str, low: int, high: int, unit: str) -> Callable[[str], tuple[int, ...]]:
    """Return an argparse ``type=`` for ``N`` or a comma-separated ``N1,N2,...`` in ``[low, high]``."""
    one = integer(name, low, high, unit)

    def parse(text: str) -> tuple[int, ...]:
        parts = [t.strip() for t in text.split(",")]
        if not all(parts):
            raise argparse.ArgumentTypeError(f"{name}={text!r}: write N or N1,N2,... ({unit})")
        return tuple(one(t) for t in parts)

    return parse


def tube_diameter_cm(text: str) -> float:
    """argparse ``type=`` of ``--diameter``: a length (``3.8cm``, ``38mm``) in cm, within the record's range."""
    from daq.store.record import RUN  # the run record's own limit on diameter_cm

    try:
        diameter_cm = parse_quantity(text, "length", name="--diameter", bare_unit="cm") / 1e4
    except UnitError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    limit = RUN["diameter_cm"].limit
    if limit is not None and not limit.contains(diameter_cm):
        raise argparse.ArgumentTypeError(limit.message("--diameter", diameter_cm))
    return diameter_cm


def add_tube_filters(p: argparse.ArgumentParser) -> None:
    """Add ``--diameter D`` and ``--rig NAME``: only runs from one tube (a store may hold several rigs)."""
    p.add_argument("--diameter", type=tube_diameter_cm, metavar="D",
                   help="only runs from the tube of this diameter, e.g. 3.8cm")
    p.add_argument("--rig", metavar="NAME", help="only runs acquired on this rig profile (daq rig add NAME)")

