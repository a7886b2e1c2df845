"""``daq recover RAWLOG... --db URL``: rebuild runs from their raw logs into a store.

For a lost or damaged database: every run a raw log holds (header, readings, steps, final
status; ``daq/store/rebuild.py``) is inserted into ``--db``.  A run that never got its final
status is stored as ``interrupted``.  For a database that survived a killed writer: a run
already there (same ``client_id``) gets only what the raw log holds beyond it (the readings
and steps not committed, the final status), never a duplicate.  Runs whose writer is gone are
marked ``interrupted`` first, as ``daq runs`` does; one whose writer lives is left alone.
Nothing in the target store is deleted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from daq.cli.common import EXIT_OK, UsageError, open_store


def add_parser(sub) -> None:
    """Add ``daq recover`` to the subcommands ``sub``."""
    p = sub.add_parser("recover", help="rebuild runs from raw logs (*.jsonl beside the database) into a store",
                       description="Rebuild runs from their raw logs after the database was lost or damaged. "
                                   "A run already in the target store (same client id) gets only the readings, "
                                   "steps and final status that its raw log holds beyond it.")
    p.add_argument("raw_logs", nargs="+", metavar="RAWLOG", help="raw log files (.jsonl), or folders of them")
    p.add_argument("--db", metavar="URL", help="target database URL (default $SILOLAB_DB, else sqlite:///silolab.db); "
                   "created if missing")
    p.add_argument("--json", action="store_true", help="print one JSON object per run")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Rebuild the runs of the given raw logs into the store (``daq recover``)."""
    from daq.store.rebuild import NoRunRecords, read_journal, rebuild
    from daq.store.recovery import mark_interrupted_runs

    files = _files(args.raw_logs)
    journals, empty = [], []
    for path in files:  # read everything first: a bad file fails before the store is touched
        try:
            journals.append(read_journal(path))
        except OSError as exc:
            raise UsageError(f"RAWLOG {str(path)!r}: cannot read it ({exc.strerror})") from None
        except NoRunRecords as exc:  # daq writes one for a start that never began a run: not a reason to stop
            empty.append(str(exc))
        except ValueError as exc:
            raise UsageError(str(exc)) from None
    if not journals:  # nothing to recover at all: say why, and create no store
        raise UsageError(empty[0] if len(empty) == 1 else f"none of the {len(empty)} raw logs holds run records "
                         f"({empty[0]})")
    for message in empty:
        print(f"daq: {message}; skipped", file=sys.stderr)
    engine = open_store(args.db, read_only=False)
    mark_interrupted_runs(engine)  # a killed writer's run: interrupted, so its tail may be filled
    for journal in journals:
        if journal.unreadable_lines:
            print(f"daq: {journal.path}: {journal.unreadable_lines} unreadable line(s) skipped "
                  "(a line cut by a crash)", file=sys.stderr)
        for outcome in rebuild(engine, journal):
            if args.json:
                print(json.dumps({"raw_log": str(journal.path), **outcome.__dict__}))
            elif outcome.skipped:
                print(f"{journal.path.name}: run {outcome.client_id} skipped: {outcome.skipped}")
            elif outcome.filled:
                print(f"{journal.path.name}: run {outcome.run_id} {outcome.status}: {outcome.steps} step(s), "
                      f"{outcome.readings} reading(s) restored from the raw log")
            else:
                print(f"{journal.path.name}: run {outcome.run_id} {outcome.status}: {outcome.steps} step(s), "
                      f"{outcome.readings} reading(s) rebuilt")
    engine.dispose()
    return EXIT_OK


def _files(names: list[str]) -> list[Path]:
    files: list[Path] = []
    for name in names:
        path = Path(name)
        if path.is_dir():
            found = sorted(path.glob("*.jsonl"))
            if not found:
                raise UsageError(f"RAWLOG {name!r}: the folder holds no .jsonl raw logs")
            files += found
        elif path.exists():
            files.append(path)
        else:
            raise UsageError(f"RAWLOG {name!r}: no such file or folder")
    return files
