"""``daq rig add|list|show|remove|default``: the rig profiles that ``daq run`` uses by name or by default.

Profiles live in one TOML file (``$SILOLAB_RIG_FILE``, else ``$XDG_CONFIG_HOME/silolab/rigs.toml``);
see :mod:`daq.rig.profile` for its format.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from contextlib import contextmanager

from daq.cli.common import EXIT_OK, UsageError, quantity

HELP = "rig profiles: a bench's device URLs and constants, so that `daq run` needs no device flags"


def add_parsers(sub) -> None:
    """Add ``daq rig`` and its verbs to the subcommands ``sub``."""
    p = sub.add_parser("rig", help=HELP, description=HELP + ". File: $SILOLAB_RIG_FILE, else "
                       "$XDG_CONFIG_HOME/silolab/rigs.toml (~/.config/silolab/rigs.toml).")
    verbs = p.add_subparsers(dest="verb", required=True, parser_class=type(p))

    add = verbs.add_parser("add", help="add (or with --replace, change) a rig profile",
                           epilog="example: daq rig add bench1 --balance /dev/ttyUSB0 --stepper /dev/ttyACM0 "
                                  "--tapper /dev/ttyACM1 --diameter 3.8cm --phi-w 22deg --default")
    add.add_argument("name", metavar="NAME", help="rig name, stored with every run on it (e.g. bench1)")
    for device, example in (("balance", "/dev/ttyUSB0"), ("stepper", "/dev/ttyACM0"), ("tapper", "/dev/ttyACM1")):
        add.add_argument(f"--{device}", required=True, metavar="URL",
                         help=f"{device} port or pyserial URL, e.g. {example}")
    add.add_argument("--diameter", type=quantity("length", "--diameter"), default=38000.0, metavar="D",
                     help="tube diameter (default 3.8cm)")
    add.add_argument("--phi-w", type=quantity("angle", "--phi-w"), metavar="ANGLE",
                     help="wall friction angle of the tube, e.g. 22deg (recorded with each run)")
    add.add_argument("--default", action="store_true", help="make it the default rig (the first rig always is)")
    add.add_argument("--replace", action="store_true", help="replace a profile of the same name")
    add.set_defaults(handler=_add)

    lst = verbs.add_parser("list", help="the profiles, the default marked *")
    lst.add_argument("--json", action="store_true", help="print JSON")
    lst.set_defaults(handler=_list)

    show = verbs.add_parser("show", help="one profile (default: the default rig)")
    show.add_argument("name", nargs="?", metavar="NAME", help="rig name (default: the default rig)")
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(handler=_show)

    remove = verbs.add_parser("remove", help="remove a profile (runs already stored keep theirs)")
    remove.add_argument("name", metavar="NAME", help="rig name")
    remove.set_defaults(handler=_remove)

    default = verbs.add_parser("default", help="make a profile the default rig")
    default.add_argument("name", metavar="NAME", help="rig name")
    default.set_defaults(handler=_default)


@contextmanager
def _profile_errors_are_usage() -> Iterator[None]:
    """A rig file that cannot be read or written, or a profile it does not hold: one line, exit 2."""
    from daq.rig.profile import ProfileError

    try:
        yield
    except ProfileError as exc:
        raise UsageError(str(exc)) from None


def _file():
    from daq.rig import profile

    path = profile.rig_file_path()
    with _profile_errors_are_usage():
        return profile, path, profile.load(path)


def _save(profile, rig_file, path) -> None:
    with _profile_errors_are_usage():
        profile.save(rig_file, path)


def _add(args: argparse.Namespace) -> int:
    profile, path, rig_file = _file()
    if args.name in rig_file.rigs and not args.replace:
        raise UsageError(f"rig {args.name!r} exists in {path}; pass --replace to change it")
    try:
        new = profile.RigProfile(name=args.name, balance=args.balance, stepper=args.stepper, tapper=args.tapper,
                                 diameter_cm=args.diameter / 1e4, phi_w_deg=args.phi_w)
    except profile.ProfileError as exc:
        raise UsageError(_flag_names(str(exc))) from None
    rig_file = rig_file.with_rig(new, make_default=args.default)
    _save(profile, rig_file, path)
    print(f"rig {new.name} saved in {path}" + (" (the default rig)" if rig_file.default == new.name else ""))
    return EXIT_OK


def _list(args: argparse.Namespace) -> int:
    _, path, rig_file = _file()
    if args.json:
        print(json.dumps({"file": str(path), "default": rig_file.default,
                          "rigs": {n: p.settings() for n, p in sorted(rig_file.rigs.items())}}))
        return EXIT_OK
    if not rig_file.rigs:
        print(f"no rig profiles in {path}; add one with `daq rig add NAME --balance ... --stepper ... --tapper ...`")
        return EXIT_OK
    for name, p in sorted(rig_file.rigs.items()):
        mark = "*" if name == rig_file.default else " "
        print(f"{mark} {name:<16} balance {p.balance}  stepper {p.stepper}  tapper {p.tapper}  "
              f"D {p.diameter_cm:g} cm" + ("" if p.phi_w_deg is None else f"  phi_w {p.phi_w_deg:g} deg"))
    return EXIT_OK


def _show(args: argparse.Namespace) -> int:
    profile, path, rig_file = _file()
    with _profile_errors_are_usage():
        p = rig_file.get(args.name)
    if args.json:
        print(json.dumps({"name": p.name, "default": p.name == rig_file.default, "file": str(path), **p.settings()}))
        return EXIT_OK
    print(f"rig {p.name}" + ("  (default)" if p.name == rig_file.default else "") + f"   from {path}")
    for key, value in p.settings().items():
        print(f"  {key:<12} {value}")
    return EXIT_OK


def _remove(args: argparse.Namespace) -> int:
    profile, path, rig_file = _file()
    with _profile_errors_are_usage():
        smaller = rig_file.without(args.name)
    _save(profile, smaller, path)
    note = "; there is no default rig now (daq rig default NAME)" if rig_file.default == args.name else ""
    print(f"rig {args.name} removed from {path}{note}")
    return EXIT_OK


def _default(args: argparse.Namespace) -> int:
    profile, path, rig_file = _file()
    with _profile_errors_are_usage():
        chosen = rig_file.get(args.name)
    _save(profile, rig_file.with_rig(chosen, make_default=True), path)
    print(f"rig {chosen.name} is the default rig")
    return EXIT_OK


def _flag_names(message: str) -> str:
    return message.replace("diameter_cm=", "--diameter diameter_cm=").replace("phi_w_deg=", "--phi-w phi_w_deg=")


# --- used by `daq run` ---------------------------------------------------------------------------

def apply_profile(args: argparse.Namespace) -> dict[str, object] | None:
    """Fill ``daq run``'s rig flags from a profile; return what to record with the run (None: no profile).

    The profile is ``--rig NAME`` if that names one, else the default rig, and is used when a
    device URL is missing (all three given and no ``--rig`` profile: the flags alone say what the
    rig is, as before profiles).  Flags given explicitly win over the profile's settings; the
    record lists them.  A profile whose three URLs are ``sim://`` runs as ``--sim SCENE`` does
    (the simulated operator pours, simulated time unless the URLs say ``realtime=1``).
    """
    if args.sim:
        return None
    from daq.rig import profile

    explicit = {"balance": args.balance, "stepper": args.stepper, "tapper": args.tapper}
    if all(explicit.values()) and args.rig is None:
        return None  # the flags say it all; the rig file is not even read
    path = profile.rig_file_path()
    with _profile_errors_are_usage():
        rig_file = profile.load(path)
        if all(explicit.values()) and args.rig not in rig_file.rigs:
            return None  # --rig is only the name stored with the run, as before profiles
        if args.rig is None and rig_file.default is None:
            return None  # nothing to fill in: `daq run` says which flags are missing
        chosen = rig_file.get(args.rig)
    overridden = [f"--{d}" for d, url in explicit.items() if url]
    given = (("--diameter", args.diameter), ("--phi-w", args.phi_w))
    overridden += [flag for flag, value in given if value is not None]
    args.rig = chosen.name
    if args.diameter is None:
        args.diameter = chosen.diameter_cm * 1e4
    if args.phi_w is None:
        args.phi_w = chosen.phi_w_deg
    if chosen.is_simulated and not any(explicit.values()):
        _as_simulated(args, chosen)
    else:
        for device, url in explicit.items():
            setattr(args, device, url or getattr(chosen, device))
    record: dict[str, object] = {"name": chosen.name, "file": str(path), **chosen.settings()}
    if overridden:
        record["overridden"] = overridden
    return record


def _as_simulated(args: argparse.Namespace, chosen) -> None:
    """Turn a profile of three sim:// URLs into ``--sim SCENE --seed N [--realtime]``."""
    from simulator import DEVICES, SimUrlError, parse_rig_urls

    try:
        first = parse_rig_urls({d: getattr(chosen, d) for d in DEVICES})
    except SimUrlError as exc:
        raise UsageError(f"rig {chosen.name!r}: {exc}") from None
    args.sim = first.scene or "ideal"  # the simulator's defaults for a new rig (simulator.wire.urls)
    if args.seed is None:
        args.seed = first.seed or 0
    args.realtime = args.realtime or bool(first.realtime)
