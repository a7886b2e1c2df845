"""Several simulated benches at once for ``daq demo --benches N``: one worker process per bench.

A lab with several identical rigs shares a campaign's fills among them, and so does the demo: one
Python process computes on one core, so on a machine with two cores two benches acquire the
campaign in about half the time.  Each bench is its own simulated rig of the same scene (the same
truth), seeded from (``--seed``, bench index) by ``bench_seed``; the fills go to the benches
round-robin (``assign``), decided before any bench starts, so that a given ``--seed`` and
``--benches`` store the same readings whatever the scheduling.  Each worker writes through its own
``RunWriter`` into the same store (SQLite WAL: writers queue on the store's busy timeout, and every
transaction of theirs takes the write lock at ``BEGIN``).  With one bench the campaign runs in this
process, exactly as it did before there were several (``run_bench``).

Signals.  The workers start with SIGINT and SIGTERM ignored and move into their own process group,
so a Ctrl-C at the terminal reaches this process only; every SIGINT/SIGTERM it receives is passed on
to each worker once that worker listens (its own ``stop_on_signals``: the first stops its fill after
the current reading, the second at once, as ``daq run`` does), so the fills already stored stay
stored and the one in progress is recorded as aborted.  A worker whose parent is gone (killed)
stops after the current reading too.  A worker that dies is reported with its exit status and the
fills it did not acquire, and the run it left open is marked interrupted.
"""

from __future__ import annotations

import hashlib
import os
import signal
import threading
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from daq.cli.signals import signals_held, signals_released
from daq.procedure.campaign import CampaignResult, FillSpec, record
from daq.procedure.fill import FillResult, StopToken
from daq.procedure.plan import FillPlan
from daq.store.record import RunStatus

POLL_S = 0.1  # how often the parent passes signals on and looks for dead workers


def default_benches() -> int:
    """Benches run by default: one per core this process may run on, at most 2.  (The readings depend on
    the bench count, since each bench has its own seed: ``--benches`` fixes it across machines.)"""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(2, cores))


def bench_seed(seed: int, index: int) -> int:
    """The simulator seed of bench ``index`` (0-based) of a campaign seeded ``seed``.

    Bench 0 keeps the campaign's seed (one bench is the demo as it always was); the others get a
    31-bit hash of (seed, index), so that no two benches of a campaign share their packings."""
    if index == 0:
        return seed
    digest = hashlib.sha256(f"silolab demo bench/{seed}/{index}".encode()).digest()
    return int.from_bytes(digest[:4], "big") & 0x7FFF_FFFF


def assign(fills: Sequence[FillSpec], benches: int) -> list[tuple[tuple[int, FillSpec], ...]]:
    """Each bench's fills, as (index in the campaign, fill): round-robin, so every bench works
    through the same series (mass by mass, then the overloads) and they finish together."""
    return [tuple((i, spec) for i, spec in enumerate(fills) if i % benches == b) for b in range(benches)]


@dataclass(frozen=True)
class BenchJob:
    """What one bench acquires: its rig, its share of the campaign, where it stores it."""

    index: int  # 0-based; shown as bench index + 1
    benches: int
    rig_name: str
    seed: int
    scene: str
    realtime: bool
    db_url: str
    campaign: str
    template: FillPlan
    fills: tuple[tuple[int, FillSpec], ...]
    config: dict[str, Any] = field(default_factory=dict)


def plan_jobs(fills: Sequence[FillSpec], benches: int, *, seed: int, scene: str, realtime: bool, db_url: str,
              campaign: str, template: FillPlan) -> list[BenchJob]:
    """One job per bench; with one bench, the rig 'demo' with ``seed`` and the run config as ever."""
    jobs = []
    for b, share in enumerate(assign(fills, benches)):
        sim: dict[str, Any] = {"scene": scene, "seed": bench_seed(seed, b), "realtime": realtime}
        if benches > 1:
            sim.update(bench=b + 1, benches=benches, campaign_seed=seed)
        jobs.append(BenchJob(index=b, benches=benches, rig_name="demo" if benches == 1 else f"demo-bench{b + 1}",
                             seed=bench_seed(seed, b), scene=scene, realtime=realtime, db_url=db_url,
                             campaign=campaign, template=template, fills=share,
                             config={"sim": sim, "demo": True}))
    return jobs


@dataclass(frozen=True)
class FillDone:
    """One fill as a bench reports it (what the progress display and the campaign's result need)."""

    index: int  # in the campaign
    bench: int  # 0-based
    spec: FillSpec
    run_id: int
    status: RunStatus
    reason: str
    n_steps: int
    density_range_g_cm3: tuple[float, float] | None
    bench_time_s: float  # on the rig's clock


def _fill_done(job: BenchJob, index: int, spec: FillSpec, fill: FillResult, bench_time_s: float) -> FillDone:
    steps = fill.steps
    densities = (steps[0].density_g_cm3, steps[-1].density_g_cm3) if steps else None
    return FillDone(index, job.index, spec, fill.run_id, fill.status, fill.reason, len(steps), densities,
                    bench_time_s)


def run_bench(job: BenchJob, engine: Any, stop: StopToken, on_fill: Callable[[FillDone], None]) -> CampaignResult:
    """Acquire ``job``'s fills on its own simulated rig in this process; return what was acquired."""
    import simulator  # lazily, like every simulated rig
    from daq.procedure.campaign import run_campaign
    from daq.rig.bench import open_sim_bench
    from daq.store.writer import RunWriter

    rig = simulator.open_rig(job.rig_name, scene=job.scene, seed=job.seed, realtime=job.realtime)
    try:
        bench = open_sim_bench(rig)
        try:
            indices = [i for i, _ in job.fills]
            last = [bench.clock.monotonic()]  # run_campaign times each fill from the end of the one before

            def report(k: int, spec: FillSpec, fill: FillResult) -> None:
                now = bench.clock.monotonic()
                on_fill(_fill_done(job, indices[k], spec, fill, now - last[0]))
                last[0] = now

            return run_campaign([spec for _, spec in job.fills], job.template, bench, RunWriter(engine),
                                campaign=job.campaign, stop=stop, on_fill=report, config=job.config)
        finally:
            bench.devices.close()
    finally:
        simulator.close_rig(job.rig_name)


# --- the worker process ----------------------------------------------------------------------------

def _worker(job: BenchJob, events: Any, parent: Any) -> None:
    """A bench's process: acquire ``job``, reporting every fill on ``events``; ``parent`` ends when
    the parent process does."""
    try:
        os.setpgid(0, 0)  # out of the terminal's foreground group: its Ctrl-C reaches the parent only
    except OSError:
        pass
    from daq.cli.signals import stop_on_signals
    from daq.store import make_engine

    token = StopToken()
    threading.Thread(target=_watch_parent, args=(parent, token), name="parent-watch", daemon=True).start()
    send = _sender(events)
    try:
        with stop_on_signals(token, quiet=True):
            # started with them blocked (signals_held: the mask is inherited): one sent before the
            # handler was in place is delivered to it now
            signals_released()
            send(("ready", job.index, os.getpid()))
            run_bench(job, make_engine(job.db_url), token, lambda done: send(("fill", done)))
    except BaseException as exc:  # noqa: BLE001 (reported to the parent, whatever it was)
        # a fault the code names (the store's, a driver's) is one line, as with one bench; a bug keeps its traceback
        from daq.errors import DaqError

        named = isinstance(exc, DaqError) or type(exc).__module__.startswith("sqlalchemy")
        send(("error", job.index, f"{type(exc).__name__}: {exc}", None if named else traceback.format_exc()))
        raise SystemExit(1) from None
    send(("done", job.index))


def _watch_parent(parent: Any, token: StopToken) -> None:
    try:
        parent.recv_bytes()  # the parent never sends: this returns only when its end is closed
    except (EOFError, OSError):
        pass
    if not token.requested:
        token.request("stopped: the demo's parent process is gone")


def _sender(conn: Any) -> Callable[[tuple], None]:
    lock = threading.Lock()

    def send(message: tuple) -> None:
        with lock:
            try:
                conn.send(message)
            except OSError:  # the parent is gone: the watch thread stops the bench
                pass
    return send


# --- the parent ------------------------------------------------------------------------------------

@dataclass
class _Worker:
    job: BenchJob
    process: Any
    events: Any
    parent_end: Any
    pid: int | None = None  # once the worker listens for signals
    forwarded: int = 0  # how many of the parent's signals it was sent
    done: bool = False
    error: str | None = None
    trace: str | None = None


@dataclass
class BenchFailure:
    """A bench whose worker ended without finishing its share."""

    bench: int  # 0-based
    pid: int | None
    why: str  # its exit status, and its error if it reported one
    fills_planned: int
    trace: str | None = None


def run_parallel(jobs: Sequence[BenchJob], *, received: list[int], on_fill: Callable[[FillDone], None],
                 on_start: Callable[[BenchJob, int], None] | None = None,
                 meanwhile: Callable[[], None] | None = None,
                 on_failure: Callable[[BenchFailure], None] | None = None) -> list[BenchFailure]:
    """Run each job in its own worker process; return the benches that failed (none: all finished).

    ``received`` is the list of signals this process has received (appended by its handler); each
    is passed on to every worker once it listens.  ``on_fill`` sees every fill as it ends, in this
    process; ``on_start`` each worker's pid as it starts listening; ``meanwhile`` is called once
    the workers are started (work of this process's own, while it waits for them); ``on_failure``
    each bench that ends without finishing its share, as soon as it has ended (the others go on).
    """
    import multiprocessing
    from multiprocessing.connection import wait

    # spawn: a fresh interpreter per bench (the parent has threads and open SQLite connections,
    # which a fork would copy in whatever state they were)
    ctx = multiprocessing.get_context("spawn")
    workers: list[_Worker] = []
    try:
        with signals_held():
            for job in jobs:
                events_in, events_out = ctx.Pipe(duplex=False)
                watch_in, watch_out = ctx.Pipe(duplex=False)
                process = ctx.Process(target=_worker, args=(job, events_out, watch_in),
                                      name=f"daq-demo-bench{job.index + 1}")
                process.start()
                events_out.close()
                watch_in.close()
                workers.append(_Worker(job, process, events_in, watch_out))
        if meanwhile is not None:
            meanwhile()
        active = list(workers)
        while active:
            _forward(received, active)
            wait([w.events for w in active], timeout=POLL_S)
            for w in list(active):
                if not _drain(w, on_fill, on_start):
                    w.process.join()
                    active.remove(w)
                    if not w.done and on_failure is not None:
                        on_failure(_failure(w))
    finally:
        for w in workers:  # on any way out: the workers stop after their current reading, and are waited for
            w.parent_end.close()
        for w in workers:
            w.process.join()
    return [_failure(w) for w in workers if not w.done]


def _forward(received: list[int], workers: Sequence[_Worker]) -> None:
    for w in workers:
        while w.pid is not None and w.forwarded < len(received):
            signum = received[w.forwarded]
            w.forwarded += 1
            try:
                os.kill(w.pid, signum)
            except OSError:  # already gone: its end is reported by _drain
                pass


def _drain(w: _Worker, on_fill: Callable[[FillDone], None],
           on_start: Callable[[BenchJob, int], None] | None) -> bool:
    """Handle every message waiting from ``w``; return False once its pipe has closed (it has ended)."""
    try:
        while w.events.poll():
            kind, *rest = w.events.recv()
            if kind == "ready":
                w.pid = rest[1]
                if on_start is not None:
                    on_start(w.job, w.pid)
            elif kind == "fill":
                on_fill(rest[0])
            elif kind == "error":
                w.error, w.trace = rest[1], rest[2]
            elif kind == "done":
                w.done = True
    except (EOFError, OSError):
        return False
    return True


def _failure(w: _Worker) -> BenchFailure:
    code = w.process.exitcode
    if code is not None and code < 0:
        status = f"killed by {signal.Signals(-code).name}"
    else:
        status = f"exit code {code}"
    why = status if w.error is None else f"{status}: {w.error}"
    return BenchFailure(w.job.index, w.pid or w.process.pid, why, len(w.job.fills), w.trace)


def merge(done: Sequence[FillDone], stopped_early: bool) -> CampaignResult:
    """The campaign's result from its fills as the benches reported them, in campaign order."""
    result = CampaignResult(stopped_early=stopped_early)
    for d in sorted(done, key=lambda d: d.index):
        record(result, d.run_id, d.status, d.reason, d.bench_time_s)
    return result
