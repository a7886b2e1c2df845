"""``daq predict``: a model's apparent mass for given poured masses — a stable contract for scripts.

JSON output (``--json``), one object: ``{"model", "version", "params", "m_inf_g",
"valid_up_to_mass_total_g", "axis_length_cm", "points": [{"mass_total_g", "overload_g",
"mass_apparent_g", "converged"}], "warnings"}``; ``converged`` is false (with a warning) wherever
the model cannot vouch for the value.  Inadmissible parameters exit with code 2 and one line.
"""

from __future__ import annotations

import argparse

from daq.cli.common import EXIT_OK, UsageError, quantity

MODEL_NAMES = ("janssen", "osl", "ife", "ife_moc", "empirical", "elastic", "elastic_coulomb")
ELASTIC = {"elastic", "elastic_coulomb"}
_PARAMS = {  # command-line flag -> (model parameter, which models take it)
    "K": ("k", {"janssen"}),
    "m_inf": ("m_inf_g", {"janssen", "empirical"}),
    "m_b": ("m_b_g", {"empirical"}),
    "eta1": ("eta1", {"osl"}),
    "eta2": ("eta2", {"osl"}),
    "tau": ("tau_deg", {"osl"}),
    "psi": ("psi_deg", {"osl"}),
    "phi": ("phi_deg", {"ife", "ife_moc"}),
    "nu": ("nu", ELASTIC),
    "lower": ("lower_um", {"elastic_coulomb"}),
    "youngs_modulus": ("youngs_modulus_pa", {"elastic_coulomb"}),
}


def add_parsers(sub) -> None:
    """Add ``daq predict`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "predict",
        help="a model's apparent mass M_e for given poured masses (stable output for scripts)",
        description=(
            "Print a model's apparent mass M_e(M_t, Q). Masses, lengths and angles need units "
            "(120g, 3.8cm, 22deg); density is in g/cm3 with or without the unit. "
            "Parameters: janssen --K or --m-inf; osl --eta1 --eta2 or --tau --psi; ife (slice form) and "
            "ife_moc (full field by characteristics, ~0.2 s) --phi; "
            "empirical --m-inf --m-b; elastic (rigid wall, friction fully mobilised) --nu, with --top free|piston "
            "and --bottom frictionless|rough (defaults: free, frictionless); elastic_coulomb (Coulomb wall, "
            "seconds per point) --nu --lower --youngs-modulus. Values the model cannot vouch for are marked "
            "unconverged."),
        epilog="example: daq predict --model osl --eta1 0.55 --eta2 1.03 --phi-w 22deg --density 1.51 "
               "--diameter 3.8cm --mass 10g 50g 120g --json",
    )
    p.add_argument("--model", required=True, choices=MODEL_NAMES, help="model name")
    p.add_argument("--mass", required=True, nargs="+", type=quantity("mass", "--mass"),
                   metavar="M_T", help="poured masses, e.g. 10g 50g 0.12kg")
    p.add_argument("--overload", type=quantity("mass", "--overload"), default=0.0, metavar="Q",
                   help="overload (piston) mass, e.g. 20g (default 0g)")
    p.add_argument("--density", required=True, type=quantity("density", "--density", "g/cm3"),
                   metavar="RHO", help="bulk packing density in g/cm3 (unit optional), e.g. 1.51")
    p.add_argument("--diameter", type=quantity("length", "--diameter"), default=38000.0, metavar="D",
                   help="tube diameter (default 3.8cm)")
    p.add_argument("--phi-w", type=quantity("angle", "--phi-w"), default=22.0, metavar="ANGLE",
                   help="wall friction angle (default 22deg)")
    p.add_argument("--dimension", type=int, choices=(2, 3), default=3, help="3: tube (default); 2: slab")
    p.add_argument("--axis-length", type=quantity("length", "--axis-length"), default=0.0, metavar="L",
                   help="OSL-3D axis regularisation length, e.g. 2mm (default 0: the model as stated)")
    p.add_argument("--K", type=float, help="Janssen's K (janssen)")
    p.add_argument("--m-inf", type=quantity("mass", "--m-inf"), help="saturation mass M_inf (janssen, empirical)")
    p.add_argument("--m-b", type=quantity("mass", "--m-b"), help="unscreened bottom mass M_b (empirical)")
    p.add_argument("--eta1", type=float, help="OSL closure coefficient eta1 (> 0)")
    p.add_argument("--eta2", type=float, help="OSL closure coefficient eta2 (mu_w eta2 < 1)")
    p.add_argument("--tau", type=quantity("angle", "--tau"), help="OSL chain angle tau (instead of eta1, eta2)")
    p.add_argument("--psi", type=quantity("angle", "--psi"), help="OSL effective friction angle psi")
    p.add_argument("--phi", type=quantity("angle", "--phi"), help="internal friction angle (ife, ife_moc)")
    p.add_argument("--nu", type=float, help="Poisson ratio nu in (0, 0.5) (elastic, elastic_coulomb)")
    p.add_argument("--top", choices=("free", "piston"), help="elastic models: the top, a free surface under "
                   "the overload's uniform pressure (default) or a rigid piston")
    p.add_argument("--bottom", choices=("frictionless", "rough"), help="elastic models: the rigid plate, "
                   "frictionless (default) or rough")
    p.add_argument("--lower", type=quantity("length", "--lower"), metavar="DELTA",
                   help="elastic_coulomb: how far the plate was lowered, e.g. 30um")
    p.add_argument("--youngs-modulus", type=float, metavar="PA",
                   help="elastic_coulomb: the packing's effective Young's modulus in Pa, e.g. 1e7")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=run)


# Parametrisations of one model that exclude each other: (model, flags, the other flags).
_ALTERNATIVES = (
    ("janssen", ("K",), ("m_inf",)),
    ("osl", ("eta1", "eta2"), ("tau", "psi")),
)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _params(args: argparse.Namespace) -> dict[str, float]:
    for model, one, other in _ALTERNATIVES:
        given_one = [f for f in one if getattr(args, f) is not None]
        given_other = [f for f in other if getattr(args, f) is not None]
        if args.model == model and given_one and given_other:
            raise UsageError(f"--model {model}: {'/'.join(map(_flag, one))} and {'/'.join(map(_flag, other))} are "
                             f"alternatives; give one of them (got {' '.join(map(_flag, given_one + given_other))})")
    params: dict[str, float] = {}
    for flag, (name, takers) in _PARAMS.items():
        value = getattr(args, flag)
        if value is None:
            continue
        if args.model not in takers:
            raise UsageError(f"{_flag(flag)} does not apply to --model {args.model}")
        params[name] = float(value)
    for flag in ("top", "bottom"):
        if getattr(args, flag) is not None and args.model not in ELASTIC:
            raise UsageError(f"--{flag} applies to the elastic models only, not to --model {args.model}")
    return params


def run(args: argparse.Namespace) -> int:
    """Print the model's apparent masses (``daq predict``)."""
    # from the defining modules: ``models.MODELS`` would read the package's list of public names first
    from models.prediction import predict
    from models.registry import MODELS

    if args.model not in MODELS:
        raise UsageError(f"model {args.model!r} is not available in this version; available: "
                         f"{', '.join(sorted(MODELS))}")
    pred = predict(
        args.model, _params(args), mass_total_g=args.mass, overload_g=args.overload,
        density_g_cm3=args.density, diameter_cm=args.diameter * 1e-4, phi_w_deg=args.phi_w,
        dimension=args.dimension, axis_length_cm=args.axis_length * 1e-4,
        top=args.top or "free", bottom=args.bottom or "frictionless",
    )
    out = pred.to_dict()
    if args.json:
        print(dumps(out))
        return EXIT_OK
    valid = out["valid_up_to_mass_total_g"]
    print(f"model {pred.model} ({pred.version})   M_inf = {pred.m_inf_g:.2f} g"
          + ("" if valid is None else f"   all values converged below M_t = {valid:.1f} g"))
    print(f"{'M_t (g)':>10} {'Q (g)':>8} {'M_e (g)':>10}  converged")
    for pt in out["points"]:
        print(f"{pt['mass_total_g']:10.2f} {pt['overload_g']:8.2f} {pt['mass_apparent_g']:10.3f}  "
              f"{'yes' if pt['converged'] else 'NO'}")
    for w in pred.warnings:
        print(f"warning: {w}")
    return EXIT_OK


_FLOAT_WORDS = {float("inf"): "Infinity", float("-inf"): "-Infinity"}


def dumps(value: object) -> str:
    """``json.dumps(value)``, the same text, without importing ``json`` (with its C accelerator some 2-4 ms
    of a one-shot ``daq predict``) for what ``--json`` prints: dicts with str keys, lists, tuples, plain ASCII
    strings, floats, ints, bools and None.  Anything else (a string with a character to escape, a value of
    another type) is left to ``json.dumps``, imported then."""
    parts: list[str] = []
    if _encode(value, parts):
        return "".join(parts)
    import json

    return json.dumps(value)


def _encode(value: object, out: list[str]) -> bool:
    """Append ``value``'s JSON to ``out`` as ``json.dumps`` writes it; False where ``dumps`` must ask json.
    (Exact types only: json writes a subclass of int or float by its parent's repr, not its own.)"""
    kind = type(value)
    if isinstance(value, str) and kind is str:
        if not (value.isascii() and value.isprintable()) or '"' in value or "\\" in value:
            return False  # an escape: json's rules
        out.append(f'"{value}"')
    elif isinstance(value, float) and kind is float:
        out.append(repr(value) if value == value and value not in _FLOAT_WORDS else _FLOAT_WORDS.get(value, "NaN"))
    elif value is None or kind is bool:
        out.append("null" if value is None else "true" if value else "false")
    elif kind is int:
        out.append(repr(value))
    elif isinstance(value, (list, tuple)) and kind in (list, tuple):
        out.append("[")
        for i, item in enumerate(value):
            if i:
                out.append(", ")
            if not _encode(item, out):
                return False
        out.append("]")
    elif isinstance(value, dict) and kind is dict:
        out.append("{")
        for i, (key, item) in enumerate(value.items()):
            if type(key) is not str:
                return False  # json writes a number's or None's key as a string: its rules
            if i:
                out.append(", ")
            if not _encode(key, out):
                return False
            out.append(": ")
            if not _encode(item, out):
                return False
        out.append("}")
    else:
        return False
    return True
