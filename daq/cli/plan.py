"""``daq plan``: which fills to make next, from the campaign in the store (``service`` imported lazily).

JSON output (``--json``), one object: ``{"density_g_cm3", "proposals": [{"mass_total_g",
"overload_g", "fills", "expected_gain": {...}, "bench_time_s", "score_per_hour"}], "current",
"fits", "basis"}`` — the same as ``GET /plan``.  Without ``--json``, a table.
"""

from __future__ import annotations

import argparse
import json
import sys

from daq.cli.common import (
    EXIT_FAILURE,
    EXIT_OK,
    add_tube_filters,
    integer,
    quantity,
    reading_store,
    target_density_g_cm3,
)


def add_parser(sub) -> None:
    """Add ``daq plan`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "plan",
        help="propose the next fills (mass, overload, how many), with what each buys and its bench time",
        description="Rank batches of fills by their expected shrink of OSL's (eta1, eta2) error ellipse and their "
                    "expected BIC gain against Janssen (and the elastic column), per hour of bench time measured "
                    "on this campaign. Candidates stay within the poured masses and overloads the campaign used "
                    "(or --overload).",
        epilog="example: daq plan --db sqlite:///silolab.db --density 1.56 --fills 5 --json",
    )
    p.add_argument("--db", metavar="URL", help="SQLAlchemy URL (default $SILOLAB_DB or sqlite:///silolab.db)")
    p.add_argument("--density", type=quantity("density", "--density", bare_unit="g/cm3"), metavar="RHO",
                   help="target density rho* in g/cm3 (default: the one bracketed by the most runs)")
    p.add_argument("--fills", type=integer("--fills", 1, 100, "fills"), default=5,
                   help="fills per proposed batch (default 5)")
    p.add_argument("--count", type=integer("--count", 1, 50, "proposals"), default=5,
                   help="how many proposals (default 5)")
    p.add_argument("--overload", type=quantity("mass", "--overload"), nargs="+", metavar="Q",
                   help="the piston set, e.g. 20g 50g 100g (default: the overloads used so far)")
    p.add_argument("--overload-mass-max", type=quantity("mass", "--overload-mass-max"), metavar="M",
                   help="heaviest column a piston may sit on (default: the heaviest loaded so far)")
    add_tube_filters(p)
    p.add_argument("--read-only", action="store_true",
                   help="open the store read-only (automatic when the file or its folder cannot be written)")
    p.add_argument("--json", action="store_true", help="print one JSON object (the GET /plan document)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Print the proposed next fills (``daq plan``)."""
    from sqlalchemy.orm import Session

    from service import analysis
    from service.analysis import planning
    from service.errors import AnalysisInputError
    from service.repository import load_runs

    # planning reads: it never creates a store, and says so when the store is read-only or damaged
    with reading_store(args.db, read_only=args.read_only) as (engine, _writable), Session(engine) as session:
        runs = analysis.in_tube(load_runs(session), args.diameter, args.rig)
    try:
        density = target_density_g_cm3(runs, args.density)
        if density is None:
            raise AnalysisInputError("the store has no run with two or more steps; give --density or acquire runs")
        doc = planning.plan(runs, density_g_cm3=density, fills=args.fills, count=args.count,
                            overloads_g=args.overload, overload_mass_total_max_g=args.overload_mass_max)
    except AnalysisInputError as exc:
        if args.json:
            print(json.dumps({"error": str(exc)}))
        print(f"daq plan: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if args.json:
        print(json.dumps(doc))
    else:
        print(_table(doc))
    return EXIT_OK


def _table(doc: dict) -> str:
    c = doc["current"]
    rivals = [k[len("delta_bic_"):] for k in c if k.startswith("delta_bic_")]
    lines = [f"rho* {doc['density_g_cm3']:g} g/cm3: {c['fills']} fills at {c['points']} points; eta2 +- "
             f"{c.get('eta2_stderr', float('nan')):.3f}; "
             + ", ".join(f"Delta BIC {r} {c[f'delta_bic_{r}']:.1f}" for r in rivals),
             f"{'M_t (g)':>8} {'Q (g)':>6} {'fills':>5} {'ellipse area':>12} {'eta2 +- after':>13} "
             + " ".join(f"{'dBIC ' + r:>14}" for r in rivals) + f" {'bench (h)':>9}"]
    for p in doc["proposals"]:
        g = p["expected_gain"]
        lines.append(f"{p['mass_total_g']:8.1f} {p['overload_g']:6.1f} {p['fills']:5d} "
                     f"{g['ellipse_area_ratio']:12.2f} {g.get('eta2_stderr_after', float('nan')):13.3f} "
                     + " ".join(f"{'+' + format(g[f'delta_bic_{r}'], '.1f'):>14}" for r in rivals)
                     + f" {p['bench_time_s'] / 3600:9.2f}")
    lines.append(f"basis: {doc['basis']}")
    return "\n".join(lines)
