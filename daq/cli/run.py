"""``daq run``: acquire one fill on a real rig (three URLs) or a simulated one (``--sim SCENE``).

Ctrl-C once: finish the current reading, stop the motor, mark the run aborted (everything
acquired is kept); twice: stop now (still kept).  SIGTERM is treated like Ctrl-C.  Exit
codes: 0 completed, 1 aborted or failed (one line saying why), 2 bad usage, or a rig whose
last run left the plate away from its start and nobody said ``--plate-checked``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import sys
from collections.abc import Callable
from dataclasses import asdict
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

from daq.cli.common import (
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_USAGE,
    PlateNotChecked,
    UsageError,
    check_store_url,
    integer,
    integer_list,
    open_store,
    quantity,
)
from daq.errors import DaqError

# The procedure, the store and the drivers are imported by the handler, not here: building this
# parser (``daq run --help``) then costs what ``daq --help`` costs (benchmarks/bench_cli_startup.py).
if TYPE_CHECKING:
    from daq.procedure.devices import Bench
    from daq.procedure.fill import FillResult
    from daq.procedure.plan import FillPlan
    from daq.store.rawlog import RawLog

SIM_DEFAULT_MASS_G = 120.0
TAPS_RANGE, STEPS_RANGE = (1, 200), (1, 10000)


def add_parser(sub) -> None:
    """Add ``daq run`` to the subcommands ``sub``."""
    p = sub.add_parser("run", help="acquire one fill: K x (tap, height, lower, relax), stored as it goes",
                       description="Acquire one fill of the column. Units are required: --lower 30um, --mass 120g. "
                                   "Ctrl-C once stops after the current reading (run kept, marked aborted).")
    # The plan's TAPS and STEPS ranges (daq.procedure.plan), written out so that --help imports no
    # procedure; tests/test_daq/test_record.py checks they agree.
    p.add_argument("--taps", required=True, type=integer_list("--taps", *TAPS_RANGE, "taps"), metavar="N",
                   help="taps before each height reading (1..200), or one count per step, e.g. 1,1,2,4,8,16 "
                        "(then the list sets the number of steps)")
    p.add_argument("--lower", required=True, type=quantity("length", "--lower"), metavar="D",
                   help="plate lowering per step, e.g. 30um (at most --max-move)")
    p.add_argument("--steps", type=integer("--steps", *STEPS_RANGE, "steps"), default=10,
                   metavar="K", help="maximum number of steps (default 10)")
    p.add_argument("--mass", type=quantity("mass", "--mass"), metavar="M_T",
                   help=f"poured mass, e.g. 120g (required on a real rig; sim default {SIM_DEFAULT_MASS_G:g}g)")
    p.add_argument("--overload", type=quantity("mass", "--overload"), default=0.0, metavar="Q",
                   help="overload piston mass, e.g. 20g (default 0g)")
    _add_rig_arguments(p)
    _add_limits_and_relaxation(p)
    _add_metadata(p)
    p.add_argument("--db", metavar="URL", help="database URL (default $SILOLAB_DB, else sqlite:///silolab.db)")
    raw = p.add_mutually_exclusive_group()
    raw.add_argument("--raw-log", metavar="DIR", help="directory for the JSON Lines log of all serial traffic "
                     "(default: <db file>.raw/ beside a SQLite database)")
    raw.add_argument("--no-raw-log", action="store_true", help="do not write the raw traffic log")
    out = p.add_mutually_exclusive_group()
    out.add_argument("--json", action="store_true", help="print one JSON object with the run's outcome")
    out.add_argument("--quiet", action="store_true", help="no progress display, only the final line")
    p.add_argument("--yes", action="store_true", help="real rig: do not wait for Enter. The tube must be empty when "
                   "the run starts: daq zeroes the bare plate, says 'pour now' and waits for the fill to show on the "
                   "balance (a loaded plate is refused, never zeroed)")
    p.add_argument("--pour-timeout", type=quantity("time", "--pour-timeout"), metavar="T",
                   help="longest wait for the poured fill to show on the balance (default 600s with --yes, else 60s)")
    p.add_argument("--home", action="store_true", help="real rig: home ($H) a stepper that boots in Alarm "
                   "(a motion: empty tube)")
    p.add_argument("--unlock", action="store_true", help="real rig: unlock ($X) a stepper found in Alarm")
    p.add_argument("--plate-checked", action="store_true",
                   help="the last run on this rig left the plate away from its start (aborted or failed): say that "
                        "you checked the tube is empty and the stage free to move; recorded with the run "
                        "(--home does not count: homing is itself a motion)")
    p.set_defaults(handler=run)


def _add_rig_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("rig (--sim, or the three device URLs, or a rig profile: see daq rig --help)")
    g.add_argument("--sim", metavar="SCENE",
                   help=f"simulated rig: a built-in scene ({', '.join(_builtin_scenes())}) or a TOML file")
    g.add_argument("--seed", type=integer("--seed", 0, 2**63 - 1, ""), metavar="N", help="simulator seed (default 0)")
    g.add_argument("--realtime", action="store_true", help="simulator: run at bench speed (wall clock)")
    for device, example in (("balance", "/dev/ttyUSB0"), ("stepper", "/dev/ttyACM0"), ("tapper", "/dev/ttyACM1")):
        g.add_argument(f"--{device}", metavar="URL", help=f"{device} port or pyserial URL, e.g. {example}")
    g.add_argument("--rig", metavar="NAME", help="rig profile to run on (daq rig list; default: the default rig "
                   "when a device URL is left out), else only the rig name stored with the run (default bench1, "
                   "or sim-SCENE)")
    g.add_argument("--diameter", type=quantity("length", "--diameter"), metavar="D",
                   help="tube diameter (real rig; default 3.8cm; a simulated rig uses its scene's)")


def _builtin_scenes() -> tuple[str, ...]:
    """The built-in scene names, read from the scene files the simulator ships, without importing it
    (importing the simulator costs ~0.4 s, four times the rest of ``daq run --help``)."""
    spec = importlib.util.find_spec("simulator")
    if spec is None or not spec.submodule_search_locations:  # an installation without the simulator
        return ()
    files = Path(next(iter(spec.submodule_search_locations)), "scenes", "files")
    return tuple(sorted(path.stem for path in files.glob("*.toml")))


def _add_limits_and_relaxation(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("safety limits and relaxation")
    g.add_argument("--max-move", type=quantity("length", "--max-move"), default=200.0, metavar="D",
                   help="per-move lowering limit (default 200um)")
    g.add_argument("--max-travel", type=quantity("length", "--max-travel"), default=3000.0, metavar="D",
                   help="total lowering limit per fill (default 3mm)")
    g.add_argument("--relax-timeout", type=quantity("time", "--relax-timeout"), default=60.0, metavar="T",
                   help="longest wait for the mass to relax after a lowering (default 60s)")
    g.add_argument("--relax-window", type=quantity("time", "--relax-window"), default=2.0, metavar="T",
                   help="window of the relaxation criterion (default 2s)")
    g.add_argument("--relax-tolerance", type=quantity("mass", "--relax-tolerance"), default=0.01, metavar="M",
                   help="largest drift over the window still counted as relaxed (default 0.01g); a decay with "
                        "time constant tau is stopped about this x tau / window above its asymptote")
    g.add_argument("--sample-period", type=quantity("time", "--sample-period"), default=0.5, metavar="T",
                   help="balance reading period while relaxing (default 0.5s)")
    g.add_argument("--plateau", type=quantity("density", "--plateau", "g/cm3"), default=0.0005, metavar="RHO",
                   help="stop when the density's fitted rise over the last 4 steps is surely below this "
                   "(default 0.0005 g/cm3; 0 = off)")


def _add_metadata(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("metadata stored with the run")
    g.add_argument("--campaign", metavar="NAME", help="campaign the run belongs to")
    g.add_argument("--bead-type", metavar="TEXT", help="e.g. 'glass beads, 2 mm'")
    g.add_argument("--bead-density", type=quantity("density", "--bead-density", "g/cm3"), metavar="RHO",
                   help="grain material density, e.g. 2.6 (g/cm3)")
    g.add_argument("--bead-diameter", type=quantity("length", "--bead-diameter"), metavar="D", help="e.g. 2mm")
    g.add_argument("--phi-w", type=quantity("angle", "--phi-w"), metavar="ANGLE",
                   help="wall friction angle, e.g. 22deg")
    g.add_argument("--phi", type=quantity("angle", "--phi"), metavar="ANGLE",
                   help="internal friction angle, e.g. 25deg")
    g.add_argument("--operator", metavar="NAME", help="who ran it")
    g.add_argument("--note", metavar="TEXT", help="free text")


def run(args: argparse.Namespace) -> int:
    """``daq run``; with ``--json``, exactly one JSON object on stdout whatever happens."""
    if not args.json:
        return _run(args)
    try:
        return _run(args)
    except PlateNotChecked as exc:
        return _json_failure("refused", exc, EXIT_USAGE, exc.plate_left)
    except UsageError as exc:
        return _json_failure("refused", exc, EXIT_USAGE)
    except (DaqError, ValueError) as exc:  # e.g. a port that will not open, a device that will not connect
        return _json_failure("failed", exc, EXIT_FAILURE)
    except KeyboardInterrupt:  # a first Ctrl-C outside the run (connecting; or after it, once reported)
        if getattr(args, "reported", False):
            return EXIT_FAILURE  # the run's object is out: never a second one
        return _json_failure("aborted", "interrupted before the run started", EXIT_FAILURE)
    except Exception as exc:  # a bug, or a store that cannot be written: still one object, and no traceback
        return _json_failure("failed", f"internal error: {exc!r}", EXIT_FAILURE)


def _json_failure(status: str, error: object, code: int, plate_left: dict[str, Any] | None = None) -> int:
    """Print the one JSON object of a run that did not get to a result (and the usual line on stderr)."""
    reason = str(error) if not isinstance(error, DaqError) else f"{type(error).__name__}: {error}"
    print(json.dumps({"run_id": None, "status": status, "reason": reason, "steps": [], "readings": 0,
                      "link_retries": {}, "warnings": [], "plate_left": plate_left}))
    print(f"daq: error: {reason}", file=sys.stderr)
    return code


def _run(args: argparse.Namespace) -> int:
    from daq.cli.rig import apply_profile
    from daq.store import RunStatus

    profile = apply_profile(args)  # a rig profile fills the device flags that were left out
    _check_rig_choice(args)
    _plan(args, 3.8 if args.diameter is None else args.diameter / 1e4)  # bad input fails before anything opens
    check_store_url(args.db)  # a bad URL or a non-database file fails before any port opens
    # An existing store that cannot take the run (damaged, another program's, write-protected,
    # unreachable) is refused before any port opens; nothing opens, nothing moves, on a rig whose
    # plate was left lowered.
    unchecked, store_checked = _check_store_and_plate(args)
    raw_log = _raw_log(args)
    try:
        rig = _open(args, raw_log)  # ports first: a rig that does not answer leaves no database behind
        try:
            engine = _open_checked_store(args, check=not store_checked)
            plan = _plan(args, rig.diameter_cm, rig.sim_rig)
            rig.config["raw_log"] = str(raw_log.path) if raw_log else None
            if profile is not None:
                rig.config["rig_profile"] = profile
            result = _acquire(args, plan, rig.bench, engine, rig.config, raw_log, unchecked)
        finally:
            rig.bench.devices.close()
            rig.close()
    finally:
        if raw_log:
            try:
                raw_log.close()
            except OSError as exc:  # a full disk: the run's own status already says so
                print(f"daq: warning: could not close the raw traffic log: {exc}", file=sys.stderr)
    shown = engine.url.render_as_string(hide_password=True)
    engine.dispose()  # its connections closed now, not when the interpreter exits (main() also runs in-process)
    _report(args, result, shown)
    return EXIT_OK if result.status is RunStatus.COMPLETED else EXIT_FAILURE


def _rig_name(args: argparse.Namespace) -> str:
    """The rig name the run is stored under (the ``rigs`` row), as ``_open`` will set it."""
    if args.sim:
        return args.rig or f"sim-{Path(args.sim).stem}"
    return args.rig or "bench1"


def _check_store_and_plate(args: argparse.Namespace) -> tuple[Any, bool]:
    """Check an existing store before the ports open; return (the plate record to acknowledge, or None;
    whether ``PRAGMA quick_check`` ran).

    A new store (no file yet, an empty file, a PostgreSQL database without our tables) is created
    only once the rig is connected.  An existing one that cannot take the run raises
    ``StoreError`` in one line, with nothing opened or written.  A rig whose last run left the
    plate away from its start is refused (usage error, one line) unless ``--plate-checked``.
    """
    from daq.store import resolve_db_url
    from daq.store.engine import sqlite_path
    from daq.store.errors import NotAStore
    from daq.store.plate_query import unchecked_plate

    path = sqlite_path(resolve_db_url(args.db))
    if path is not None and (not path.exists() or path.stat().st_size == 0):
        return None, False  # a new store has no earlier run (and is not created before the ports open)
    from sqlalchemy.exc import SQLAlchemyError

    try:
        engine = open_store(args.db, read_only=False, create=False, check=path is not None)
    except NotAStore as exc:
        if path is not None and not exc.empty:
            raise  # another program's SQLite file
        return None, False  # no tables yet, or a shared server database without ours: created once connected
    try:
        found = unchecked_plate(engine, _rig_name(args))
    except SQLAlchemyError:
        found = None  # a store written by an older daq: no plate records to honour
    finally:
        engine.dispose()
    if found is None:
        return None, path is not None
    ended = "ended" if found.writer_gone is None else f"was cut off ({found.writer_gone}), likely"
    plate = f"run {found.run_id} on rig {found.rig!r} {ended} with the plate {found.plate.describe()}"
    if not args.plate_checked:
        raise PlateNotChecked(f"{plate}: check that the tube is empty and the stage free to move, then start again "
                              "with --plate-checked", {"run_id": found.run_id, **asdict(found.plate)})
    print(f"daq: {plate}; checked (--plate-checked), recorded with this run", file=sys.stderr)
    return found, path is not None


def _open_checked_store(args: argparse.Namespace, *, check: bool) -> Any:
    """Open the store for writing (after ``PRAGMA quick_check`` unless it just ran); mark runs of dead
    writers interrupted."""
    from daq.store.recovery import mark_interrupted_runs

    engine = open_store(args.db, read_only=False, check=check)
    recovered = mark_interrupted_runs(engine)
    if recovered:
        print(f"daq: marked run(s) {', '.join(map(str, recovered))} interrupted (their writer is gone)",
              file=sys.stderr)
    return engine


def _check_rig_choice(args: argparse.Namespace) -> None:
    urls = [args.balance, args.stepper, args.tapper]
    if args.sim and any(urls):
        raise UsageError("give either --sim SCENE or the device URLs (--balance/--stepper/--tapper), not both")
    if not args.sim:
        if not all(urls):
            missing = [f"--{n}" for n, u in zip(("balance", "stepper", "tapper"), urls, strict=True) if not u]
            raise UsageError(f"a real rig needs {', '.join(missing)}, or a rig profile (daq rig add NAME --balance "
                             f"... --default); or use --sim SCENE for a simulated rig")
        for flag in ("seed", "realtime"):
            if getattr(args, flag) not in (None, False):
                raise UsageError(f"--{flag} only applies to a simulated rig (--sim SCENE)")
        if args.mass is None:
            raise UsageError("--mass is required on a real rig (the poured mass, e.g. --mass 120g)")
        if not args.yes and not sys.stdin.isatty():
            raise UsageError("no terminal to ask the operator to pour: run interactively, or pass --yes")


def _plan(args: argparse.Namespace, diameter_cm: float, rig: Any = None) -> FillPlan:
    """Build the plan from the flags; a simulated ``rig`` fills in the metadata its scene knows."""
    from daq.errors import PlanError
    from daq.procedure.plan import FillMetadata, FillPlan, RelaxCriterion, RigLimits
    from daq.rig.bench import sim_fill_metadata

    given = dict(bead_type=args.bead_type, bead_density_g_cm3=args.bead_density,
                 bead_diameter_mm=None if args.bead_diameter is None else args.bead_diameter / 1000,
                 phi_w_deg=args.phi_w, phi_deg=args.phi, operator=args.operator, note=args.note)
    try:
        metadata = sim_fill_metadata(rig, **given) if rig is not None else FillMetadata(**given)
        return FillPlan(
            mass_total_g=args.mass if args.mass is not None else SIM_DEFAULT_MASS_G, overload_g=args.overload,
            taps_per_step=args.taps[0], tap_schedule=args.taps if len(args.taps) > 1 else (),
            lower_um=args.lower, steps=args.steps, diameter_cm=diameter_cm,
            limits=RigLimits(max_move_um=args.max_move, max_travel_um=args.max_travel),
            relax=RelaxCriterion(window_s=args.relax_window, tolerance_g=args.relax_tolerance,
                                 timeout_s=args.relax_timeout, sample_period_s=args.sample_period),
            metadata=metadata, density_plateau_g_cm3=args.plateau,
            pour_timeout_s=args.pour_timeout or (600.0 if args.yes else 60.0))
    except PlanError as exc:
        raise UsageError(_flag_names(str(exc))) from None


def _flag_names(message: str) -> str:
    # Plan errors name the plan's fields; at the command line, name the flags people typed.
    for field, flag in (("lower_um", "--lower"), ("mass_total_g", "--mass"), ("overload_g", "--overload"),
                        ("max_move_um", "--max-move"), ("max_travel_um", "--max-travel"),
                        ("timeout_s", "--relax-timeout"), ("window_s", "--relax-window"),
                        ("tolerance_g", "--relax-tolerance"), ("sample_period_s", "--sample-period"),
                        ("diameter_cm", "--diameter"), ("density_plateau_g_cm3", "--plateau"),
                        ("bead_density_g_cm3", "--bead-density"), ("bead_diameter_mm", "--bead-diameter"),
                        ("phi_w_deg", "--phi-w"), ("phi_deg", "--phi")):
        message = message.replace(f"{field}=", f"{flag} {field}=")
    return message.replace("per-move limit of", "per-move limit (--max-move) of").replace(
        "total-travel limit of", "total-travel limit (--max-travel) of")


def _raw_log(args: argparse.Namespace) -> RawLog | None:
    from daq.store import resolve_db_url
    from daq.store.rawlog import RawLog, default_raw_log_dir

    if args.no_raw_log:
        return None
    where = Path(args.raw_log) if args.raw_log else default_raw_log_dir(resolve_db_url(args.db))
    if where is None:
        return None
    name = f"{datetime.now(UTC):%Y%m%dT%H%M%S}-{os.getpid()}.jsonl"
    try:
        return RawLog(where / name)
    except OSError as exc:
        raise UsageError(f"--raw-log {str(where)!r}: cannot write there ({exc.strerror})") from None


class _OpenRig(NamedTuple):
    bench: Bench
    config: dict[str, Any]  # stored with the run
    diameter_cm: float
    close: Callable[[], None]
    sim_rig: Any = None  # the simulator's Rig, for a simulated rig


def _open(args: argparse.Namespace, raw_log: RawLog | None) -> _OpenRig:
    """Open the rig named by the flags."""
    if args.sim:
        return _open_sim(args, raw_log)
    from daq.rig.bench import open_bench
    from daq.rig.operators import BenchOperator

    urls = {"balance": args.balance, "stepper": args.stepper, "tapper": args.tapper}
    bench = open_bench(urls, rig_name=args.rig or "bench1", operator=BenchOperator(assume_yes=args.yes),
                       home=args.home, unlock=args.unlock, max_move_um=args.max_move, traffic=raw_log)
    diameter_cm = 3.8 if args.diameter is None else args.diameter / 1e4
    return _OpenRig(bench, {"urls": urls}, diameter_cm, lambda: None)


def _open_sim(args: argparse.Namespace, raw_log: RawLog | None) -> _OpenRig:
    import simulator  # lazily: only simulated rigs load the simulator (and the models behind it)
    from daq.rig.bench import open_sim_bench

    if not hasattr(simulator, "open_rig"):
        raise UsageError("--sim: this installation's simulator has no simulated rig yet (simulator.open_rig)")
    name = "cli"
    seed = 0 if args.seed is None else args.seed
    rig = simulator.open_rig(name, scene=args.sim, seed=seed, realtime=args.realtime)
    try:
        diameter_cm = _scene_diameter_cm(rig)
        _check_pour(rig, args)
        if args.diameter is not None and abs(args.diameter / 1e4 - diameter_cm) > 1e-9:
            raise UsageError(f"--diameter {args.diameter / 1e4:g}cm disagrees with scene {args.sim!r} "
                             f"({diameter_cm:g} cm); leave --diameter out for a simulated rig")
        bench = open_sim_bench(rig, max_move_um=args.max_move, traffic=raw_log)
    except BaseException:
        simulator.close_rig(name)
        raise
    bench.devices.rig_name = args.rig or f"sim-{Path(args.sim).stem}"
    config = {"sim": {"scene": args.sim, "seed": seed, "realtime": args.realtime, "urls": rig.urls}}
    return _OpenRig(bench, config, diameter_cm, lambda: simulator.close_rig(name), rig)


def _scene_diameter_cm(rig: Any) -> float:
    return float(rig.scene.rig.diameter_cm)


def _check_pour(rig: Any, args: argparse.Namespace) -> None:
    """Refuse, before any run row exists, a fill the scene's truth model cannot vouch for."""
    mass_g = args.mass if args.mass is not None else SIM_DEFAULT_MASS_G
    try:  # the same check Rig.pour makes, through the public API
        rig.true_apparent_mass_g(mass_g, args.overload, rig.scene.compaction.loose_density_g_cm3)
    except ValueError as exc:
        raise UsageError(f"--mass/--overload: {exc}") from None


def _acquire(args: argparse.Namespace, plan: FillPlan, bench: Bench, engine: Any, config: dict[str, Any],
             raw_log: RawLog | None = None, acknowledged: Any = None) -> FillResult:
    from daq.cli.progress import ProgressDisplay
    from daq.cli.signals import stop_on_signals
    from daq.procedure.fill import StopToken, run_fill
    from daq.store.writer import RunWriter

    live = sys.stderr.isatty() and not (args.quiet or args.json)
    display = ProgressDisplay(sys.stderr, live=live) if not (args.quiet or args.json) else None
    token = StopToken()
    with stop_on_signals(token, keep_ignoring=True):  # after a Ctrl-C, nothing may cut the exit short
        writer = RunWriter(engine, journal=raw_log)  # the raw log also gets every record, before the commit
        result = run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator, stop=token,
                          progress=display, campaign=args.campaign, config=config, software_version=_version(),
                          acknowledged=acknowledged)
    if display:
        display.close()
    return result


def _report(args: argparse.Namespace, result: FillResult, db_url: str) -> None:
    from daq.store import RunStatus

    steps = result.steps
    ok = result.status is RunStatus.COMPLETED
    line = f"run {result.run_id} {result.status.value}: {result.reason.splitlines()[0]}"
    if not ok:  # one line for a run that did not complete: its warnings (where the plate is) go with it, as stored
        line += "".join(f"; {w}" for w in result.warnings)
    if args.json:
        print(json.dumps({"run_id": result.run_id, "status": result.status.value, "reason": result.reason,
                          "db": db_url, "steps": [s.__dict__ for s in steps], "readings": result.readings,
                          "link_retries": result.link_retries, "warnings": result.warnings,
                          "plate_left": None if result.plate_left is None else asdict(result.plate_left)}),
              flush=True)
        args.reported = True
        if not ok:
            print(f"daq: {line}", file=sys.stderr)
        return
    print(line if ok else f"daq: {line}", file=sys.stdout if ok else sys.stderr)
    if steps and not args.quiet:
        print(f"  {len(steps)} step(s): rho {steps[0].density_g_cm3:.4f} -> {steps[-1].density_g_cm3:.4f} g/cm3, "
              f"M_e {steps[0].mass_apparent_g:.3f} -> {steps[-1].mass_apparent_g:.3f} g; "
              f"{result.readings} readings in {db_url}")
    for warning in result.warnings if ok else ():
        print(f"daq: warning: {warning}", file=sys.stderr)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("silolab")
    except PackageNotFoundError:
        return "unknown"
