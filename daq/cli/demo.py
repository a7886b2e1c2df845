"""``daq demo``: the paper's campaign on the simulated rig, end to end, then the live service.

Acquires (through the real drivers, over ``sim://`` ports, stored as it goes) about 12 poured masses
x 30 fills with the density rising over each fill, plus overload series at small M_t; then prints a
Table-1-like summary per target density (IFE, Janssen, OSL, empirical, elastic: E, BIC and parameters
with their errors, against the simulator's truth, and which model the BIC prefers; ``--scene elastic``
runs the same campaign on an elastic world), writes Fig. 1 and Fig. 2 as SVG and PNG, prints what
accuracy costs in lab time (fills per mass -> bench time -> parameter spread), and serves the result
as ``daq serve`` does until Ctrl-C.  The fills are shared among ``--benches`` simulated benches
acquiring at once, one worker process each (``daq/cli/benches.py``; one bench: in this process).
``simulator`` and ``service`` are imported lazily.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from daq.cli.common import EXIT_FAILURE, EXIT_OK, UsageError, integer, open_store

if TYPE_CHECKING:  # the procedure and the store are imported by the handler, not to parse arguments
    from daq.cli.benches import FillDone
    from daq.cli.report_worker import LabTimeWorker
    from daq.procedure.campaign import CampaignResult, FillSpec
    from daq.procedure.plan import FillPlan

# Compaction follows a logarithmic law, so taps growing by ~sqrt(2) a step sweep the density in
# steps of 0.003-0.011 g/cm3 (paper scene: 1.517 after 1 tap, 1.600 after 128).  Steps that close
# matter: each run's M_e(rho*) is interpolated linearly between the two bracketing steps, and
# M_e(rho) is curved (measured on the noise-free rig: +0.067 g at 61 g, 1.53 g/cm3, with steps
# 0.015 apart, a bias that 30 fills per mass resolve; a third of that here).
TAP_SCHEDULE = (1, 1, 1, 1, 2, 2, 3, 5, 7, 9, 13, 19, 26, 38)
LOWER_UM = 30.0
# Stopping the relaxation when the drift over the window falls to the tolerance leaves about
# tolerance x tau / window above the asymptote (daq/procedure/relax.py): 0.01 g for the paper scene's tau = 5 s,
# below the standard error of a 30-fill mean even at the lightest fill (~0.025 g at 11 g).
RELAX = dict(window_s=2.0, tolerance_g=0.004, timeout_s=120.0)  # a RelaxCriterion
OVERLOADS_G = (20.0, 50.0, 100.0)
OVERLOAD_MASSES = 8


def add_parsers(sub) -> None:
    """Add ``daq demo`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "demo",
        help="the paper's whole campaign on the simulated rig: acquire, summarise, plot, serve",
        description="Acquire a simulated campaign through the real drivers (scene 'paper' by default; on "
                    "several simulated benches at once, see --benches), print "
                    "a Table-1-like summary and the lab-time table, write Fig. 1 and Fig. 2, then serve the "
                    "results (as `daq serve`) until Ctrl-C.",
    )
    p.add_argument("--masses", type=integer("--masses", 3, 40, "poured masses"), default=12, metavar="N",
                   help="number of poured masses without overload, spread up to the scene's limit (default 12)")
    p.add_argument("--fills", type=integer("--fills", 2, 200, "fills"), default=30, metavar="N",
                   help="fills per poured mass (default 30)")
    p.add_argument("--overload-fills", type=integer("--overload-fills", 0, 100, "fills"), default=8, metavar="N",
                   help="fills per (mass, overload) of the overload series; 0 = none (default 8)")
    p.add_argument("--seed", type=integer("--seed", 0, 2**31 - 1, ""), default=0, help="simulator seed (default 0)")
    p.add_argument("--scene", default="paper",
                   help="simulator scene, a built-in name (paper: OSL truth; elastic: elastic truth; ...) or a "
                        "TOML file (default paper)")
    p.add_argument("--db", metavar="URL", help="SQLAlchemy URL (default $SILOLAB_DB or sqlite:///silolab.db)")
    p.add_argument("--out", default="silolab-demo", metavar="DIR", help="where the figures go (default ./silolab-demo)")
    p.add_argument("--benches", type=integer("--benches", 1, 16, "benches"), default=None, metavar="N",
                   help="simulated benches acquiring the campaign at once, one process each (default: one per "
                        "core, at most 2; 1 = in this process)")
    p.add_argument("--realtime", action="store_true",
                   help="run the rig at bench speed (use with small --masses/--fills)")
    p.add_argument("--no-serve", action="store_true", help="end after the summary instead of serving")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="TCP port to serve on (default 8000)")
    p.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Acquire the campaign, summarise and plot it, then serve it (``daq demo``)."""
    from daq.cli.benches import default_benches
    from daq.cli.serve import check_port_free
    from daq.store import resolve_db_url
    from daq.store.engine import redact_url

    if not args.no_serve:  # before the campaign, not after it: a busy port would waste the whole run
        check_port_free(args.host, args.port)
    elif not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port} is outside 1..65535")
    import simulator  # lazily, like every simulated rig

    engine = open_store(args.db)
    try:
        rig = simulator.open_rig("demo", scene=args.scene, seed=args.seed, realtime=args.realtime)
    except ValueError as exc:  # unknown scene, bad TOML (the simulator names the problem)
        raise UsageError(f"--scene {args.scene!r}: {exc}") from None
    helper = None
    try:
        fills, overloads = plan_campaign(rig, args)
        benches = max(1, min(args.benches or default_benches(), len(fills)))
        if benches > 1 and _private_to_a_process(resolve_db_url(args.db)):
            if args.benches:  # asked for: refused, not silently acquired into stores that vanish
                raise UsageError(f"--benches {args.benches}: the store {redact_url(resolve_db_url(args.db))} is "
                                 "in memory, private to each process; give a database file or a server, or "
                                 "--benches 1")
            benches = 1  # the default: one bench, in this process, which can see its in-memory store
        if benches > 1:  # a core for each bench: the report's lab-time table gets one of its own too
            from daq.cli.report_worker import LabTimeWorker

            helper = LabTimeWorker()
        result, dead = _acquire(rig, fills, engine, args, benches)
        if not result.completed:
            print("daq demo: no fill completed; nothing to summarise", file=sys.stderr)
            return EXIT_FAILURE
        _report(engine, result, rig, overloads, Path(args.out), helper)
    finally:
        simulator.close_rig("demo")
        if helper is not None:
            helper.close()
    if dead:  # the summary is of what was stored, not of the whole campaign: say so last, and do not serve it
        print(f"daq demo: {dead} bench(es) died: the summary above is of the fills stored, not of the whole "
              "campaign", file=sys.stderr)
        return EXIT_FAILURE
    if args.no_serve:
        return EXIT_OK
    if result.stopped_early:  # Ctrl-C or SIGTERM during the campaign: asked to end, not to start a server
        print("daq demo: the campaign was stopped before its end, so the summary above is of the fills stored; "
              "not serving (`daq serve` serves them)", file=sys.stderr)
        return EXIT_OK
    from daq.cli import serve as serve_cmd

    return serve_cmd.run(argparse.Namespace(host=args.host, port=args.port, db=args.db, log_level="warning"))


def plan_campaign(rig: Any, args: argparse.Namespace) -> tuple[list[FillSpec], tuple[float, ...]]:
    """The campaign's fills in the order a lab makes them (``args.masses`` x ``args.fills``, then the
    overload series), and its overloads."""
    from daq.procedure.campaign import series
    from models.spacing import sqrt_spaced_masses_g

    limits = rig.scene.rig
    bottom = _smallest_gaugeable_mass_g(rig.scene)
    fills = series(sqrt_spaced_masses_g(bottom, limits.mass_total_max_g, args.masses), args.fills)
    overloads = tuple(q for q in OVERLOADS_G if q <= limits.overload_max_g) if args.overload_fills else ()
    small = sqrt_spaced_masses_g(bottom, limits.overload_mass_total_max_g, OVERLOAD_MASSES) if overloads else []
    for q in overloads:
        fills += series(small, args.overload_fills, overload_g=q)
    return fills, overloads


def _smallest_gaugeable_mass_g(scene: Any) -> float:
    """The smallest fill whose fully compacted column the height gauge still reads (10 % margin)."""
    area_cm2 = math.pi * (scene.rig.diameter_cm / 2.0) ** 2
    return math.ceil(1.1 * scene.tapper.gauge_min_mm / 10.0 * area_cm2 * scene.compaction.max_density_g_cm3)


def fill_template(rig: Any) -> FillPlan:
    """The procedure of every fill of the demo on ``rig`` (its mass and overload are set per fill)."""
    from daq.procedure.plan import FillPlan, RelaxCriterion
    from daq.rig.bench import sim_fill_metadata

    return FillPlan(mass_total_g=1.0, tap_schedule=TAP_SCHEDULE, lower_um=LOWER_UM, relax=RelaxCriterion(**RELAX),
                    diameter_cm=float(rig.scene.rig.diameter_cm), metadata=sim_fill_metadata(rig))


def _private_to_a_process(url: str) -> bool:
    """True if the store at ``url`` is an in-memory SQLite database: each process that opens it gets
    its own, so a bench's worker would acquire into a store that vanishes with it."""
    from daq.store.engine import sqlite_path

    return url.startswith("sqlite") and sqlite_path(url) is None


def _acquire(rig: Any, fills: list[FillSpec], engine: Any, args: argparse.Namespace,
             n: int) -> tuple[CampaignResult, int]:
    """Acquire the campaign on ``n`` benches; return what was acquired and how many benches died."""
    from daq.cli import benches as benches_mod
    from daq.cli.signals import stop_on_signals
    from daq.procedure.fill import StopToken
    from daq.store import resolve_db_url
    from daq.store.engine import redact_url

    template = fill_template(rig)
    campaign = f"demo-{args.scene}-seed{args.seed}-{time.strftime('%Y%m%dT%H%M%S')}"
    jobs = benches_mod.plan_jobs(fills, n, seed=args.seed, scene=args.scene, realtime=args.realtime,
                                 db_url=resolve_db_url(args.db), campaign=campaign, template=template)
    on = f" on {n} benches" if n > 1 else ""
    print(f"daq demo: campaign {campaign}: {len(fills)} fills{on} on scene {args.scene!r} (seed {args.seed}) "
          f"into {redact_url(resolve_db_url(args.db))}", file=sys.stderr)
    progress = _FillProgress(len(fills), sys.stderr)
    token = StopToken()
    if n == 1:  # in this process, on the rig the caller opened, as the demo always ran
        with stop_on_signals(token):
            result = benches_mod.run_bench(jobs[0], engine, token, progress)
        progress.done(result)
        return result, 0
    received: list[int] = []
    done: list[benches_mod.FillDone] = []

    def on_fill(fill: benches_mod.FillDone) -> None:
        done.append(fill)
        progress(fill)

    def on_start(job: benches_mod.BenchJob, pid: int) -> None:
        progress.say(f"daq demo: bench {job.index + 1} of {n} (rig {job.rig_name!r}, seed {job.seed}, pid {pid}): "
                     f"{len(job.fills)} fills")

    unheard: list[int] = []  # fills a dead bench stored but did not live to report
    started = datetime.now(UTC).replace(tzinfo=None)  # the store's times are naive UTC

    def on_failure(failure: benches_mod.BenchFailure) -> None:
        unheard.extend(_settle_dead_bench(failure, engine, started, heard={d.run_id for d in done}))

    with stop_on_signals(token, on_signal=received.append):
        failures = benches_mod.run_parallel(jobs, received=received, on_fill=on_fill, on_start=on_start,
                                            meanwhile=_import_the_report, on_failure=on_failure)
    result = benches_mod.merge(done, stopped_early=token.requested or bool(failures))
    result.run_ids.extend(unheard)
    result.completed.extend(unheard)
    progress.done(result)
    return result, len(failures)


def _import_the_report() -> None:
    """Import the report's modules (the service, the models, matplotlib: seconds) in a thread, while
    this process only waits for its benches; ``_report`` then finds them imported."""
    import importlib
    import threading

    def load() -> None:
        try:
            importlib.import_module("service.report")
            importlib.import_module("service.repository")
        except Exception:  # noqa: BLE001 (the report imports them again, and says what fails)
            pass

    threading.Thread(target=load, name="import-report", daemon=True).start()


def _settle_dead_bench(failure: Any, engine: Any, since: datetime, heard: set[int]) -> list[int]:
    """Say that a bench died and what it stored, from the store (its last fill may be committed but
    not reported), and mark its open run interrupted, at once; return the completed runs it stored
    that were not reported."""
    from daq.store import RunStatus
    from daq.store.recovery import mark_interrupted_runs, runs_by_writer

    f = failure
    try:
        marked = mark_interrupted_runs(engine, writer_pid=f.pid)
        rows = runs_by_writer(engine, f.pid, since)
    except Exception as exc:  # noqa: BLE001 (the next `daq runs` marks them as well)
        why = "" if str(exc) in f.why else f": {exc}"  # the store's own fault, already said once
        print(f"daq demo: bench {f.bench + 1} (pid {f.pid}) died ({f.why}); what it stored could not be read{why}",
              file=sys.stderr)
        return []
    completed = [run_id for run_id, status in rows if status == RunStatus.COMPLETED.value]
    print(f"daq demo: bench {f.bench + 1} (pid {f.pid}) died ({f.why}) after {len(completed)} of its "
          f"{f.fills_planned} fills; the other {f.fills_planned - len(completed)} were not acquired"
          + (f"; its open run {', '.join(map(str, marked))} marked interrupted" if marked else ""), file=sys.stderr)
    if f.trace:
        sys.stderr.write(f.trace)
    return [run_id for run_id in completed if run_id not in heard]


class _FillProgress:
    """One status line per fill on a terminal (redrawn), a line every 25 fills otherwise."""

    def __init__(self, total: int, stream: Any) -> None:
        self.total, self.stream, self.live = total, stream, stream.isatty()
        self.started = time.monotonic()
        self.count = 0

    def __call__(self, fill: FillDone) -> None:
        from daq.store import RunStatus

        self.count += 1
        done = self.count
        elapsed = time.monotonic() - self.started
        left = elapsed / done * (self.total - done)
        spec = fill.spec
        rho = (f"rho {fill.density_range_g_cm3[0]:.3f}->{fill.density_range_g_cm3[1]:.3f}"
               if fill.density_range_g_cm3 else "no steps")
        line = (f"fill {done}/{self.total}: M_t {spec.mass_total_g:g} g, Q {spec.overload_g:g} g, "
                f"{fill.n_steps} steps, {rho}, {fill.status.value}   [{elapsed:.0f} s, ~{left:.0f} s left]")
        if fill.status is not RunStatus.COMPLETED:
            self.stream.write(("\r\x1b[K" if self.live else "") + f"{line}: {fill.reason.splitlines()[0]}\n")
        elif self.live:
            self.stream.write("\r\x1b[K" + line)
        elif done % 25 == 0 or done == self.total:
            self.stream.write(line + "\n")
        self.stream.flush()

    def say(self, line: str) -> None:
        """Write a line of its own (clearing a status line being redrawn)."""
        self.stream.write(("\r\x1b[K" if self.live else "") + line + "\n")
        self.stream.flush()

    def done(self, result: CampaignResult) -> None:
        if self.live:
            self.stream.write("\n")
        hours = sum(result.fill_times_s) / 3600.0
        self.stream.write(f"daq demo: {len(result.completed)} fills completed, {len(result.failed)} failed, "
                          f"{len(result.aborted)} aborted in {time.monotonic() - self.started:.0f} s "
                          f"({hours:.1f} h of simulated bench time)\n")
        for run_id, reason in result.failed[:5]:
            self.stream.write(f"daq demo:   run {run_id} failed: {reason}\n")


# The names report.write_figures gives (Fig. 1 and Fig. 2 at a density): only these are ever removed.
FIGURE_GLOBS = ("fig1_ensemble_rho*.svg", "fig1_ensemble_rho*.png", "fig2_overload_rho*.svg", "fig2_overload_rho*.png")


def _clear_earlier_figures(out_dir: Path, keep: list[Path]) -> None:
    """Remove the figures an earlier campaign left in ``out_dir``, so that it holds this campaign's only.

    A Fig. 2 of a campaign with overloads (or a Fig. 1 at another density) beside this campaign's
    Fig. 1 would read as one campaign's results.  Other files in the folder are left alone."""
    kept = {p.resolve() for p in keep}
    stale = sorted({p for pattern in FIGURE_GLOBS for p in out_dir.glob(pattern) if p.resolve() not in kept})
    for path in stale:
        path.unlink(missing_ok=True)
    if stale:
        print(f"daq demo: removed {len(stale)} figure file(s) of an earlier campaign from {out_dir}: "
              + ", ".join(p.name for p in stale), file=sys.stderr)


def _report(engine: Any, result: CampaignResult, rig: Any, overloads: tuple[float, ...], out_dir: Path,
            helper: LabTimeWorker | None = None) -> None:
    from sqlalchemy.orm import Session

    from service import report
    from service.repository import load_runs

    # in the campaign's order, not the store's: benches acquiring at once interleave their run ids as
    # they happen to, and the bootstrap's draws (and the last bits of every mean) follow the order
    order = {run_id: i for i, run_id in enumerate(result.run_ids)}
    with Session(engine) as session:
        runs = sorted((r for r in load_runs(session) if r.run_id in order and r.status == "completed"),
                      key=lambda r: order[r.run_id])
    unloaded = [r for r in runs if r.overload_g == 0.0]
    densities, notes = report.choose_densities(unloaded)
    if densities and helper is not None:  # computed there while this process fits the summary
        helper.submit(unloaded, densities[len(densities) // 2], result.mean_fill_time_s)
    print("\n## Summary (Table 1 of the paper, on this campaign)\n")
    for note in notes:
        print(f"  ({note})")
    for rho in densities:
        text, _ = report.summary(runs, rho, report.truth_for(rig.truth_at, rho))
        print(text + "\n")
    if not densities:
        _clear_earlier_figures(out_dir, keep=[])
        return
    middle = densities[len(densities) // 2]
    written = report.write_figures(runs, out_dir, density_g_cm3=middle,
                                   overload_density_g_cm3=middle if overloads else None, overloads_g=overloads)
    _clear_earlier_figures(out_dir, keep=written)
    print("Figures: " + ", ".join(str(p) for p in written))
    print(f"\n## What accuracy costs in lab time (rho* = {middle:.2f} g/cm3, bootstrap over fills)\n")
    try:
        print(helper.table() if helper is not None else report.lab_time_table(unloaded, middle,
                                                                                result.mean_fill_time_s))
    except ValueError as exc:  # a campaign stopped early: too few masses to bootstrap
        print(f"(not computed: {exc})")
        return
    print(f"\n(one fill = {result.mean_fill_time_s / 60:.1f} min of bench time in this scene: taps, lowering and "
          f"relaxation; pouring not included)")
