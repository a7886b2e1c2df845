"""Pieces every ``daq`` subcommand shares: exit codes, the usage error, unit-aware arguments."""

from __future__ import annotations

import argparse
import contextlib
import math
import sys
from collections.abc import Callable, Iterator
from typing import Any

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

    ``read_only`` None: a SQLite file that can only be read (write-protected, its folder not
    writable, a read-only mount: ``read_only_reason``) is opened read-only, anything else for
    writing, with its tables created unless ``create`` is False (then a database without them
    is refused).  ``read_only`` False is a writer: a read-only file is refused (usage error,
    exit 2), and so is a damaged one (``PRAGMA quick_check``, ``StoreDamaged``, exit 1).
    A wrong URL or a missing driver is a usage error (exit 2); a store that cannot be opened
    or is another program's database raises ``StoreError`` (one line, exit 1).  Neither
    creates a file.
    """
    from daq.store.engine import make_engine, read_only_reason, resolve_db_url, sqlite_path
    from daq.store.errors import StoreUrlError

    url = resolve_db_url(db)
    path = sqlite_path(url)
    why = read_only_reason(path) if path is not None else None
    if read_only is None:
        read_only = why is not None
    elif not read_only:
        if why is not None:  # root could write a chmod a-w file anyway: the mode bits are the archive's label
            raise UsageError(f"the database {path} is read-only ({why}); nothing was written. "
                             "Write to a writable copy, or make it writable (chmod u+w) if it is not an archive")
        check = True  # every writer: never into a damaged file
    try:
        return make_engine(url, read_only=read_only, must_exist=must_exist, check=check, create=create)
    except StoreUrlError as exc:
        raise UsageError(f"--db: {exc}") from None


@contextlib.contextmanager
def reading_store(db: str | None, *, read_only: bool = False, create: bool = False) -> Iterator[tuple[Any, bool]]:
    """Open the store for a reading command; yield ``(engine, writable)``; close it on the way out.

    One line on stderr says when the store is read-only (asked with ``--read-only``, or the
    file can only be read), and one more, after the command's work, when ``PRAGMA quick_check``
    finds it damaged (then ``writable`` is False too: nothing, not even the marking of
    interrupted runs, is written to it).  A read that meets the damage fails with its own one
    line instead, and the warning is not repeated.
    """
    from daq.store.engine import (
        opened_immutable,
        read_only_reason,
        redact_url,
        resolve_db_url,
        sqlite_path,
        store_damage,
    )

    url = resolve_db_url(db)
    path = sqlite_path(url)
    why = read_only_reason(path) if path is not None else None
    engine = open_store(db, read_only=True if read_only or why is not None else None, must_exist=True, create=create)
    try:
        if read_only or why is not None:
            said = "--read-only" if read_only and why is None else why
            extra = "; what its -wal file holds is not read" if opened_immutable(engine) and _has_wal(path) else ""
            shown = path or redact_url(url)
            print(f"daq: the database {shown} is read-only ({said}): reading only, nothing is written{extra}",
                  file=sys.stderr)
        damage = store_damage(engine)
        yield engine, damage is None and not read_only and why is None
        if damage is not None:
            print(f"daq: warning: the database {path} is damaged (quick_check: {damage}); what was read may be "
                  f"incomplete. Back it up, then rebuild its runs from the raw logs with `daq recover`",
                  file=sys.stderr)
    finally:
        engine.dispose()


def _has_wal(path) -> bool:
    wal = path.with_name(path.name + "-wal") if path is not None else None
    return wal is not None and wal.exists() and wal.stat().st_size > 0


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


def target_density_g_cm3(runs: list[Any], given_g_cm3: float | None) -> float | None:
    """``--density`` if given, else the density bracketed by the most runs; None when no run brackets one.

    A store of several tubes and no ``--diameter``/``--rig`` raises the service's
    ``AnalysisInputError``, naming them, rather than choosing for one tube (``daq plan``,
    ``daq export --ensemble``; ``service`` is imported here, not at start-up).
    """
    from service import analysis

    density = given_g_cm3 or analysis.campaign(runs).suggested_density_g_cm3
    if density is None:
        analysis.one_tube([r for r in runs if not r.excluded])  # several tubes: name them and the filter
    return density
