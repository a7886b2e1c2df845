"""``daq runs``, ``daq show ID``, ``daq export ID``, ``daq exclude ID``, ``daq include ID``.

Reading commands also run the start-up recovery: a run left ``running`` by a writer that
is gone is marked ``interrupted`` the first time anyone looks.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from sqlalchemy.orm import Session

from daq.cli.common import (
    EXIT_OK,
    UsageError,
    add_tube_filters,
    integer,
    open_store,
    quantity,
    reading_store,
    target_density_g_cm3,
)
from daq.store import RunStatus
from daq.store.engine import for_writing
from daq.store.queries import RunNotFound, list_runs, run_record, set_excluded, utc_text
from daq.store.recovery import mark_interrupted_runs

DEFAULT_LIMIT = 50
EXPORT_HELP = "one run, or the ensemble at a density, as CSV, JSON or netCDF (for pandas and xarray)"


def add_parsers(sub) -> None:
    """Add ``runs``, ``show``, ``export``, ``exclude`` and ``include`` to ``sub``."""
    p = sub.add_parser("runs", help="list the runs in the store, newest first")
    p.add_argument("--status", choices=[s.value for s in RunStatus], help="only runs with this status")
    add_tube_filters(p)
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

    p = sub.add_parser("export", help=EXPORT_HELP,
                       description="One run (ID), or with --ensemble the averaged M_e(M_t) points at a density "
                                   "(the same points as GET /ensemble), as CSV (a '#' header says the units and "
                                   "where the numbers come from), JSON, or netCDF (CF style; xarray.open_dataset "
                                   "reads it).",
                       epilog="examples: daq export 12 --format nc -o run12.nc; "
                              "daq export --ensemble --density 1.56 --overload 30g --format csv -o ens.csv")
    p.add_argument("run_id", nargs="?", type=integer("ID", 1, 2**63 - 1, ""), metavar="ID",
                   help="the run to export (not with --ensemble)")
    p.add_argument("--ensemble", action="store_true", help="the ensemble at --density instead of one run")
    add_tube_filters(p)  # --diameter, --rig: with --ensemble, the one tube to average
    p.add_argument("--format", choices=["csv", "json", "nc"], default="csv", help="output format (default csv)")
    p.add_argument("--readings", action="store_true",
                   help="one run: the raw balance readings instead of the steps (csv), besides them (nc)")
    p.add_argument("--density", type=quantity("density", "--density", bare_unit="g/cm3"), metavar="RHO",
                   help="--ensemble: target density rho* in g/cm3 (default: the one bracketed by the most runs)")
    p.add_argument("--overload", type=quantity("mass", "--overload"), default=0.0, metavar="Q",
                   help="--ensemble: overload Q (default 0 g)")
    p.add_argument("--mass-tolerance", type=quantity("mass", "--mass-tolerance"), default=0.5, metavar="M",
                   help="--ensemble: runs whose M_t agree within this are one point (default 0.5 g)")
    p.add_argument("--overload-tolerance", type=quantity("mass", "--overload-tolerance"), default=0.5, metavar="M",
                   help="--ensemble: runs whose Q is within this of --overload are used (default 0.5 g)")
    p.add_argument("--include-unrelaxed", action="store_true",
                   help="--ensemble: also use steps whose relaxation timed out")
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
        rows = list_runs(session, status=args.status, limit=None if limit is None else limit + 1,
                         diameter_cm=args.diameter, rig=args.rig)
    if limit is not None and len(rows) > limit:
        rows = rows[:limit]
        print(f"daq: the newest {limit} runs; more are stored (--limit N or --all to see them)", file=sys.stderr)
    if args.json:
        print(json.dumps([{**r.__dict__, "started_at_utc": utc_text(r.started_at_utc)} for r in rows]))
        return EXIT_OK
    print(f"{'id':>5} {'status':<11} {'started (UTC)':<20} {'rig':<12} {'M_t g':>8} {'Q g':>6} {'steps':>7} "
          f"{'rho g/cm3':>15}  excl")
    for r in rows:
        rho = f"{r.density_first_g_cm3:.3f}-{r.density_last_g_cm3:.3f}" if r.steps else "-"
        print(f"{r.id:>5} {r.status:<11} {r.started_at_utc:%Y-%m-%dT%H:%M:%SZ} {(r.rig or '-')[:12]:<12} "
              f"{r.mass_total_g:>8.2f} {r.overload_g:>6.2f} {_steps(r):>7} {rho:>15}  "
              f"{'yes' if r.excluded else ''}")
    return EXIT_OK


def _steps(row) -> str:
    """``3/10``: steps recorded of those planned; a run that planned none (an old upload) shows its count."""
    return f"{row.steps}" if row.steps_planned is None else f"{row.steps}/{row.steps_planned}"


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
    """Write one run, or the ensemble at a density, as CSV, JSON or netCDF (``daq export``)."""
    from service import export as files  # the serialisers the service's content negotiation uses too

    if args.ensemble:
        if args.run_id is not None:
            raise UsageError("give a run ID or --ensemble, not both")
        if args.readings:
            raise UsageError("--readings is for one run, not --ensemble")
        return _export_ensemble(args, files)
    if args.run_id is None:
        raise UsageError("give a run ID, or --ensemble for the ensemble at a density")
    with _session(args) as session:
        record = _record(session, args.run_id, readings=args.format != "csv" or args.readings)
    if args.format == "json":
        _emit(json.dumps(record, indent=1) + "\n", args.output)
        return EXIT_OK
    document = files.run_document(record, readings=args.readings)
    if args.format == "nc":
        _emit(files.to_netcdf(document), args.output)
    else:
        _emit(files.to_csv(document, leading=[("run_id", record["id"])]), args.output)
    return EXIT_OK


def _export_ensemble(args: argparse.Namespace, files) -> int:
    from service import analysis
    from service.errors import AnalysisInputError
    from service.repository import load_runs

    with _session(args) as session:
        runs = analysis.in_tube(load_runs(session), args.diameter, args.rig)
    try:
        density = target_density_g_cm3(runs, args.density)
        if density is None:
            raise UsageError("the store has no run with two or more steps; give --density or acquire runs first")
        # Rounded as GET /ensemble rounds its query (service/http/routes/results.py): the same selection, points.
        sel = analysis.Selection(round(density, 9), round(args.overload, 9), round(args.mass_tolerance, 9), None,
                                 args.include_unrelaxed, overload_tolerance_g=round(args.overload_tolerance, 9),
                                 diameter_cm=args.diameter, rig=args.rig)
        doc = analysis.ensemble(runs, sel)
    except AnalysisInputError as exc:  # e.g. a store of several tubes and no --diameter
        raise UsageError(str(exc)) from None
    if args.format == "json":
        _emit(json.dumps(doc.model_dump(mode="json", exclude_unset=True), indent=1) + "\n", args.output)
    else:
        document = files.ensemble_document(doc)
        _emit(files.to_netcdf(document) if args.format == "nc" else files.to_csv(document), args.output)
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


def _emit(data: str | bytes, output: str | None) -> None:
    if output is None:
        if isinstance(data, bytes):
            if sys.stdout.isatty():
                raise UsageError("--format nc is binary: give --output FILE, or redirect stdout to a file")
            sys.stdout.flush()
            sys.stdout.buffer.write(data)
            sys.stdout.buffer.flush()
        else:
            sys.stdout.write(data)
        return
    target = Path(output)
    # Write beside the target and rename: a crash never leaves half an export under its name.
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.")
    except OSError as exc:
        raise UsageError(f"--output {output!r}: cannot write there ({exc.strerror})") from None
    try:
        if isinstance(data, bytes):
            with os.fdopen(fd, "wb") as binary:
                binary.write(data)
        else:
            with os.fdopen(fd, "w", encoding="utf-8", newline="") as handle:
                handle.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
