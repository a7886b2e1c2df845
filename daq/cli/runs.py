"""``daq runs``, ``daq show ID``, ``daq export ID``, ``daq exclude ID``, ``daq include ID``.

Reading commands also run the start-up recovery: a run left ``running`` by a writer that
is gone is marked ``interrupted`` the first time anyone looks.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy.orm import Session

from daq.cli.common import EXIT_OK, UsageError, integer, open_store, reading_store
from daq.store import RunStatus
from daq.store.engine import for_writing
from daq.store.queries import READING_COLUMNS, STEP_COLUMNS, RunNotFound, list_runs, run_record, set_excluded
from daq.store.recovery import mark_interrupted_runs

DEFAULT_LIMIT = 50


def add_parsers(sub) -> None:
    """Add ``runs``, ``show``, ``export``, ``exclude`` and ``include`` to ``sub``."""
    p = sub.add_parser("runs", help="list the runs in the store, newest first")
    p.add_argument("--status", choices=[s.value for s in RunStatus], help="only runs with this status")
    many = p.add_mutually_exclusive_group()
    many.add_argument("--limit", type=integer("--limit", 1, 10**9, "runs"), default=DEFAULT_LIMIT, metavar="N",
                      help=f"the newest N runs (default {DEFAULT_LIMIT})")
    many.add_argument("--all", action="store_true", help="every run")
    _read_only_flag(p)
    _common(p, runs)

    p = sub.add_parser("show", help="one run: metadata, steps, events")
    p.add_argument("run_id", type=integer("ID", 1, 2**63 - 1, ""), metavar="ID")
    _read_only_flag(p)
    _common(p, show)

    p = sub.add_parser("export", help="one run as CSV (steps, or raw readings) or JSON (everything)")
    p.add_argument("run_id", type=integer("ID", 1, 2**63 - 1, ""), metavar="ID")
    p.add_argument("--format", choices=["csv", "json"], default="csv", help="output format (default csv)")
    p.add_argument("--readings", action="store_true", help="csv: the raw balance readings instead of the steps")
    p.add_argument("--output", "-o", metavar="FILE", help="write to FILE (atomically) instead of stdout")
    p.add_argument("--db", metavar="URL", help="database URL (default $SILOLAB_DB, else sqlite:///silolab.db)")
    _read_only_flag(p)
    p.set_defaults(handler=export)

    for name, verb in (("exclude", "exclude a run from analysis"), ("include", "include an excluded run again")):
        p = sub.add_parser(name, help=f"{verb} (never deletes; recorded with the reason)")
        p.add_argument("run_id", type=integer("ID", 1, 2**63 - 1, ""), metavar="ID")
        p.add_argument("--reason", required=True, metavar="TEXT", help="why (stored in the run's events)")
        _common(p, exclude if name == "exclude" else include)


def _read_only_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--read-only", action="store_true",
                   help="open the store read-only (SQLite mode=ro; automatic when the file or its folder "
                        "cannot be written): nothing is written, not even interrupted-run marks")


def _common(p: argparse.ArgumentParser, handler) -> None:
    p.add_argument("--db", metavar="URL", help="database URL (default $SILOLAB_DB, else sqlite:///silolab.db)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(handler=handler)


def runs(args: argparse.Namespace) -> int:
    """List the newest runs (``daq runs``)."""
    limit = None if args.all else args.limit
    with _session(args) as session:  # one row more than shown tells whether runs were left out
        rows = list_runs(session, status=args.status, limit=None if limit is None else limit + 1)
    if limit is not None and len(rows) > limit:
        rows = rows[:limit]
        print(f"daq: the newest {limit} runs; more are stored (--limit N or --all to see them)", file=sys.stderr)
    if args.json:
        print(json.dumps([{**r.__dict__, "started_at_utc": r.started_at_utc.isoformat()} for r in rows]))
        return EXIT_OK
    print(f"{'id':>5} {'status':<11} {'started (UTC)':<19} {'rig':<12} {'M_t g':>8} {'Q g':>6} {'steps':>7} "
          f"{'rho g/cm3':>15}  excl")
    for r in rows:
        rho = f"{r.density_first_g_cm3:.3f}-{r.density_last_g_cm3:.3f}" if r.steps else "-"
        print(f"{r.id:>5} {r.status:<11} {r.started_at_utc:%Y-%m-%d %H:%M:%S} {(r.rig or '-')[:12]:<12} "
              f"{r.mass_total_g:>8.2f} {r.overload_g:>6.2f} {f'{r.steps}/{r.steps_planned}':>7} {rho:>15}  "
              f"{'yes' if r.excluded else ''}")
    return EXIT_OK


def show(args: argparse.Namespace) -> int:
    """Print one run (``daq show ID``)."""
    with _session(args) as session:
        record = _record(session, args.run_id, readings=False)
    if args.json:
        print(json.dumps(record))
        return EXIT_OK
    reason = record["status_reason"]
    print(f"run {record['id']}  {record['status']}" + (f" ({reason.splitlines()[0]})" if reason else ""))
    for key in ("started_at_utc", "ended_at_utc", "mass_total_g", "overload_g", "diameter_cm", "taps_per_step",
                "lower_um", "steps_planned", "bead_type", "operator", "note", "writer_host", "writer_pid"):
        if record[key] is not None:
            print(f"  {key:<16} {record[key]}")
    print(f"  {'rig':<16} {(record['rig'] or {}).get('name')}   campaign {record['campaign']}")
    if record["excluded"]:
        print(f"  EXCLUDED: {record['exclusion_reason']}")
    print(f"  {'k':>3} {'taps':>5} {'H mm':>7} {'rho g/cm3':>10} {'plate um':>9} {'M_e g':>9} {'relaxed':>8}")
    for s in record["steps"]:
        print(f"  {s['step_index']:>3} {s['taps_total']:>5} {s['height_mm']:>7.2f} {s['density_g_cm3']:>10.4f} "
              f"{s['plate_position_um']:>9.0f} {s['mass_apparent_g']:>9.3f} {'yes' if s['relaxed'] else 'NO':>8}")
    for e in record["events"]:
        print(f"  event {e['at_utc']} {e['kind']}: {e['detail'].splitlines()[0] if e['detail'] else ''}")
    return EXIT_OK


def export(args: argparse.Namespace) -> int:
    """Write one run as CSV or JSON (``daq export ID``)."""
    with _session(args) as session:
        record = _record(session, args.run_id, readings=args.format == "json" or args.readings)
    if args.format == "json":
        text = json.dumps(record, indent=1) + "\n"
    else:
        columns = READING_COLUMNS if args.readings else STEP_COLUMNS
        rows = record["readings"] if args.readings else record["steps"]
        buffer = io.StringIO()
        writer = csv.DictWriter(buffer, fieldnames=["run_id", *columns], lineterminator="\n")
        writer.writeheader()
        writer.writerows({"run_id": record["id"], **row} for row in rows)
        text = buffer.getvalue()
    _emit(text, args.output)
    return EXIT_OK


def exclude(args: argparse.Namespace) -> int:
    """Exclude a run from analysis, with the reason (``daq exclude ID``)."""
    return _set_excluded(args, True)


def include(args: argparse.Namespace) -> int:
    """Include an excluded run again, with the reason (``daq include ID``)."""
    return _set_excluded(args, False)


def _set_excluded(args: argparse.Namespace, excluded: bool) -> int:
    engine = for_writing(open_store(args.db, read_only=False, must_exist=True, create=False))
    try:
        with Session(engine) as session, session.begin():
            set_excluded(session, args.run_id, excluded=excluded, reason=args.reason)
    except RunNotFound as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise UsageError(f"--reason: {exc}") from None
    finally:
        engine.dispose()
    word = "excluded" if excluded else "included again"
    print(json.dumps({"run_id": args.run_id, "excluded": excluded}) if args.json else f"run {args.run_id} {word}")
    return EXIT_OK


@contextlib.contextmanager
def _session(args: argparse.Namespace) -> Iterator[Session]:
    # Reading never creates a store, nor its tables in a file that lacks them; a read-only store
    # (--read-only, a write-protected file or folder, a read-only mount) or a damaged one is left
    # exactly as it is (no interrupted-run marking either).  Closed on the way out.
    with reading_store(args.db, read_only=getattr(args, "read_only", False)) as (engine, writable):
        if writable:
            mark_interrupted_runs(engine)
        with Session(engine) as session:
            yield session


def _record(session: Session, run_id: int, *, readings: bool) -> dict:
    try:
        return run_record(session, run_id, readings=readings)
    except RunNotFound as exc:
        raise UsageError(str(exc)) from None


def _emit(text: str, output: str | None) -> None:
    if output is None:
        sys.stdout.write(text)
        return
    target = Path(output)
    # Write beside the target and rename: a crash never leaves half an export under its name.
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    except OSError as exc:
        raise UsageError(f"--output {output!r}: cannot write there ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
            handle.write(text)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
