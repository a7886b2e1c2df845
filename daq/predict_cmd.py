"""``daq predict``: a model's apparent mass for given poured masses — a stable contract for scripts.

JSON output (``--json``): ``{"model", "m_inf_g", "points": [{"mass_total_g", "overload_g",
"mass_apparent_g", "converged"}], "warnings"}``.  Inadmissible parameters exit with code 2.
"""

from __future__ import annotations

import argparse
import json

from .cli_common import EXIT_OK, UsageError, quantity


def add_parser(sub) -> None:  # type: ignore[no-untyped-def]
    p = sub.add_parser(
        "predict",
        help="a model's apparent mass M_e for given poured masses (stable output for scripts)",
        description="Print a model's apparent mass M_e(M_t, Q). Units are required: 120g, 3.8cm, 22deg.",
    )
    p.add_argument("--model", required=True, choices=["janssen", "empirical"], help="model name")
    p.add_argument("--mass", required=True, nargs="+", type=quantity("mass", "--mass"),
                   metavar="M_T", help="poured masses, e.g. 10g 50g 0.12kg")
    p.add_argument("--overload", type=quantity("mass", "--overload"), default=0.0, metavar="Q",
                   help="overload (piston) mass, e.g. 20g (default 0g)")
    p.add_argument("--density", required=True, type=quantity("density", "--density", "g/cm3"),
                   metavar="RHO", help="bulk packing density in g/cm3 (unit optional), e.g. 1.51")
    p.add_argument("--diameter", type=quantity("length", "--diameter"), default=38000.0,
                   metavar="D", help="tube diameter (default 3.8cm)")
    p.add_argument("--phi-w", type=quantity("angle", "--phi-w"), default=22.0, metavar="ANGLE",
                   help="wall friction angle (default 22deg)")
    p.add_argument("--K", type=float, help="Janssen's K (janssen)")
    p.add_argument("--m-inf", type=quantity("mass", "--m-inf"), help="Janssen part M_inf (empirical)")
    p.add_argument("--m-b", type=quantity("mass", "--m-b"), help="unscreened bottom mass M_b (empirical)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    import models

    diameter_cm = args.diameter * 1e-4
    rig = dict(density_g_cm3=args.density, diameter_cm=diameter_cm, phi_w_deg=args.phi_w)
    if args.model == "janssen":
        if args.K is None:
            raise UsageError("--model janssen needs --K")
        m_inf = models.janssen_m_inf_g(k=args.K, **rig)
        m_e = models.janssen_apparent_mass_g(args.mass, m_inf_g=m_inf, overload_g=args.overload)
    else:
        if args.m_inf is None or args.m_b is None:
            raise UsageError("--model empirical needs --m-inf and --m-b")
        m_inf = models.empirical_m_inf_g(m_inf_g=args.m_inf, m_b_g=args.m_b)
        m_e = models.empirical_apparent_mass_g(args.mass, m_inf_g=args.m_inf, m_b_g=args.m_b,
                                               overload_g=args.overload)
    points = [
        {"mass_total_g": float(mt), "overload_g": float(args.overload), "mass_apparent_g": float(me),
         "converged": True}
        for mt, me in zip(args.mass, m_e)
    ]
    out = {"model": args.model, "m_inf_g": float(m_inf), "points": points, "warnings": []}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"model {args.model}   M_inf = {m_inf:.2f} g")
        print(f"{'M_t (g)':>10} {'Q (g)':>8} {'M_e (g)':>10}")
        for pt in points:
            print(f"{pt['mass_total_g']:10.2f} {pt['overload_g']:8.2f} {pt['mass_apparent_g']:10.2f}")
    return EXIT_OK
