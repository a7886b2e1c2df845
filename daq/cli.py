"""The ``daq`` command line: acquisition at the bench, and a stable ``predict`` for scripts.

Exit codes: 0 ok, 2 bad usage (one line on stderr, no traceback), 1 hardware/run failure.
``models`` and ``simulator`` are imported lazily, only by the subcommands that need them,
so that driving real hardware never loads the physics or the simulated rig.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from . import predict_cmd, serve_cmd
from .cli_common import EXIT_USAGE, UsageError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # argparse would print usage + exit 2; keep one line
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="daq", description="Acquisition and analysis for granular-column experiments.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    predict_cmd.add_parser(sub)
    serve_cmd.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    debug = "--debug" in (argv if argv is not None else sys.argv[1:])
    try:
        args = parser.parse_args(argv)
        return args.handler(args)
    except UsageError as exc:
        print(f"daq: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as exc:  # models reject inadmissible input with ValueError
        if debug:
            raise
        print(f"daq: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
