"""The ``daq`` command line: acquisition at the bench, the run store, and ``predict`` for scripts.

Exit codes: 0 ok, 2 bad usage (one line on stderr, no traceback), 1 hardware/run failure
(one line on stderr; the traceback only with ``--debug``).

Start-up is lazy: this module imports no command.  ``main`` looks at the command word, imports
only that command's module (which itself imports the store, the procedure, ``models``,
``simulator`` or ``service`` only where its handler needs them), and lists the other commands
by the one-line help in :data:`COMMANDS`.  ``daq --help`` therefore loads neither numpy nor
SQLAlchemy; ``daq run --help`` still prints every option of ``run``, because asking for a
command's help builds that command's full parser.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys
from collections.abc import Sequence

from daq.cli.common import EXIT_FAILURE, EXIT_OK, EXIT_USAGE, UsageError

TYPE_CHECKING = False  # importing typing costs start-up time, and `daq --help` never needs it
if TYPE_CHECKING:
    from typing import NoReturn

# command -> (module that defines it, one-line help).  The help is repeated here so that listing
# the commands needs no import; tests/test_daq/test_cli_startup.py checks it matches the module's.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("daq.cli.run", "acquire one fill: K x (tap, height, lower, relax), stored as it goes"),
    "runs": ("daq.cli.runs", "list the runs in the store, newest first"),
    "show": ("daq.cli.runs", "one run: metadata, steps, events"),
    "export": ("daq.cli.runs", "one run, or the ensemble at a density, as CSV, JSON or netCDF (for pandas and xarray)"),
    "exclude": ("daq.cli.runs", "exclude a run from analysis (never deletes; recorded with the reason)"),
    "include": ("daq.cli.runs", "include an excluded run again (never deletes; recorded with the reason)"),
    "rig": ("daq.cli.rig", "rig profiles: a bench's device URLs and constants, so that `daq run` needs no device "
                           "flags"),
    "predict": ("daq.cli.predict", "a model's apparent mass M_e for given poured masses (stable output for scripts)"),
    "plan": ("daq.cli.plan",
             "propose the next fills (mass, overload, how many), with what each buys and its bench time"),
    "serve": ("daq.cli.serve", "serve the REST API (/docs) and the live page (/) on the run store"),
    "demo": ("daq.cli.demo", "the paper's whole campaign on the simulated rig: acquire, summarise, plot, serve"),
    "recover": ("daq.cli.recover", "rebuild runs from raw logs (*.jsonl beside the database) into a store"),
}

# A value such as -21.2deg, -5g or -.5 is a (negative) value, never an option: no option of daq
# starts with a digit.  argparse's own test accepts only bare numbers (-21.2, not -21.2deg).
_NEGATIVE_VALUE = re.compile(r"^-\.?\d")


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_VALUE

    def error(self, message: str) -> NoReturn:  # argparse would print usage + exit 2; keep one line
        raise UsageError(message)


def _command_word(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not a top-level option)."""
    for word in argv:
        if not word.startswith("-"):
            return word
    return None


def build_parser(only: str | None = None, *, listed: bool = True) -> argparse.ArgumentParser:
    """The ``daq`` parser, every command complete; with ``only``, just that command's module is imported
    and its commands built (``only=""``: none), the others are listed by their help, or with ``listed=False``
    left out (a command's own run or help needs only its parser, and argparse takes about half a millisecond
    to add each listed one: some 5 ms of a one-shot ``daq predict``)."""
    parser = _Parser(prog="daq", description="Acquisition and analysis for granular-column experiments.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors, log serial traffic")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    done: set[str] = set()
    for name, (module_name, help_text) in COMMANDS.items():
        if name in done:
            continue
        if only is None or COMMANDS.get(only, ("",))[0] == module_name:
            module = importlib.import_module(module_name)
            before = set(sub.choices)
            (getattr(module, "add_parsers", None) or module.add_parser)(sub)
            done |= set(sub.choices) - before
        elif listed:
            sub.add_parser(name, help=help_text)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``daq`` with ``argv`` (default: the process's arguments); return the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    args = None
    logging.basicConfig(level=logging.DEBUG if debug else logging.ERROR, format="%(name)s: %(message)s")
    try:
        command = _command_word(argv)
        if command in COMMANDS:  # the other commands are listed only where the top level's help shows them
            parser = build_parser(only=command, listed=bool({"-h", "--help"} & set(argv[:argv.index(command)])))
        else:
            parser = build_parser(only="")
        args = parser.parse_args(argv)
        code = args.handler(args)
        sys.stdout.flush()  # a reader that went away (| head) shows here, inside this try, not at exit
        return code
    except BrokenPipeError:
        return _pipe_closed()
    except UsageError as exc:
        print(f"daq: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:  # outside a run (connecting, a query): nothing to keep but the store
        if debug:
            raise
        print("daq: interrupted", file=sys.stderr)
        return EXIT_FAILURE
    except Exception as exc:
        return _failure(exc if debug else _as_store_error(exc, getattr(args, "db", None)), debug)


def _pipe_closed() -> int:
    """The reader of stdout went away (``daq runs --all | head -1``): end quietly, as ``cat`` does.

    What is still buffered for stdout is dropped, and stdout pointed at /dev/null, so that the
    interpreter's flush at exit does not raise (and print) the same error again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout without a file descriptor (tests' capture)
        pass
    return EXIT_OK


def _as_store_error(exc: Exception, db: str | None) -> Exception:
    """A database driver error met after the store was opened (a damaged page found by a query) in one line."""
    if "sqlalchemy" not in sys.modules:  # then it cannot be one, and importing SQLAlchemy costs start-up time
        return exc
    from sqlalchemy.exc import DBAPIError

    if not isinstance(exc, DBAPIError):
        return exc
    from daq.store.engine import resolve_db_url, store_error

    return store_error(exc, resolve_db_url(db))


def _failure(exc: Exception, debug: bool) -> int:
    from daq.errors import DaqError  # cheap, but only needed when something went wrong

    if isinstance(exc, DaqError):  # hardware: a port that will not open, a device that will not connect
        if debug:
            raise exc
        print(f"daq: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if isinstance(exc, ValueError):  # models and the simulator reject inadmissible input with ValueError
        if debug:
            raise exc
        print(f"daq: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    raise exc


if __name__ == "__main__":
    sys.exit(main())
