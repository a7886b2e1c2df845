"""``daq demo --benches N``: several simulated benches in worker processes, into one store.

What must hold: the readings a bench stores depend on (--seed, --benches) only, not on how the
processes were scheduled (each bench's share, acquired alone in this process and in another order,
stores the same); a Ctrl-C at the terminal stops every bench after its current reading and keeps
every fill; a worker that dies is reported, its open run marked interrupted, and the exit code says so.
"""

from __future__ import annotations

import argparse
import os
import signal
import sqlite3
import subprocess
import sys
import time
from contextlib import closing
from pathlib import Path

import pytest

from daq.cli import benches, main
from daq.cli.demo import _report, fill_template, plan_campaign
from daq.procedure.campaign import FillSpec
from daq.procedure.fill import StopToken
from daq.store import make_engine
from tests.helpers.orphans import dies_with_parent

SMALL = ["--masses", "3", "--fills", "3", "--overload-fills", "0", "--seed", "7"]


def acquired(db: Path) -> dict[str, list[tuple]]:
    """Each rig's runs in the order it made them: the fill, its steps and its readings (no ids, no wall times)."""
    with closing(sqlite3.connect(db, timeout=10)) as conn:
        out: dict[str, list[tuple]] = {}
        runs = conn.execute("select runs.id, rigs.name, mass_total_g, overload_g, status from runs "
                            "join rigs on rigs.id = runs.rig_id order by runs.id").fetchall()
        for run_id, rig, mass, overload, status in runs:
            steps = conn.execute("select step_index, taps_total, height_mm, density_g_cm3, plate_position_um, "
                                 "mass_apparent_g, relax_time_s, t_end_s from steps where run_id = ? "
                                 "order by step_index", (run_id,)).fetchall()
            readings = conn.execute("select step_index, t_s, mass_g, stable, phase from readings where run_id = ? "
                                    "order by id", (run_id,)).fetchall()
            out.setdefault(rig, []).append((mass, overload, status, steps, readings))
        return out


def test_seeds_and_shares_are_fixed_before_any_bench_starts() -> None:
    fills = [FillSpec(float(m)) for m in range(7)]
    shares = benches.assign(fills, 3)
    assert [[i for i, _ in share] for share in shares] == [[0, 3, 6], [1, 4], [2, 5]]
    assert sorted((i, spec.mass_total_g) for share in shares for i, spec in share) == [(i, float(i)) for i in range(7)]
    assert benches.bench_seed(5, 0) == 5  # one bench: the demo's own seed
    seeds = {benches.bench_seed(s, b) for s in range(20) for b in range(1, 4)}
    assert len(seeds) == 60 and all(0 <= s < 2**31 for s in seeds)
    assert benches.bench_seed(5, 1) == benches.bench_seed(5, 1) != benches.bench_seed(6, 1)


def test_one_bench_is_the_demo_as_it_was_and_more_record_their_bench() -> None:
    fills = [FillSpec(10.0), FillSpec(20.0), FillSpec(30.0)]
    kw = dict(seed=4, scene="paper", realtime=False, db_url="sqlite:///x.db", campaign="c", template=None)
    [one] = benches.plan_jobs(fills, 1, **kw)
    assert (one.rig_name, one.seed, one.fills) == ("demo", 4, tuple(enumerate(fills)))
    assert one.config == {"sim": {"scene": "paper", "seed": 4, "realtime": False}, "demo": True}  # as before
    first, second = benches.plan_jobs(fills, 2, **kw)
    assert (first.rig_name, second.rig_name) == ("demo-bench1", "demo-bench2")
    assert second.config["sim"] == {"scene": "paper", "seed": benches.bench_seed(4, 1), "realtime": False,
                                    "bench": 2, "benches": 2, "campaign_seed": 4}


@pytest.mark.slow
def test_two_benches_store_and_report_what_each_bench_acquires_alone_in_any_order(tmp_path, capsys) -> None:
    db = tmp_path / "parallel.db"
    code = main(["demo", *SMALL, "--benches", "2", "--no-serve", "--db", f"sqlite:///{db}",
                 "--out", str(tmp_path / "figs")])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "9 fills completed, 0 failed, 0 aborted" in err
    assert "bench 1 of 2 (rig 'demo-bench1', seed 7," in err and "bench 2 of 2 (rig 'demo-bench2'" in err
    parallel = acquired(db)
    assert sorted(parallel) == ["sim:demo-bench1", "sim:demo-bench2"]
    assert [len(parallel[rig]) for rig in sorted(parallel)] == [5, 4]  # fills 1, 3, 5, 7, 9 and 2, 4, 6, 8
    assert parallel["sim:demo-bench1"] != parallel["sim:demo-bench2"]  # two rigs, two seeds: other packings
    assert "| 3 | " in out  # the lab-time table has its row

    # the same shares, acquired here one bench after the other, the second bench first (so that its
    # runs have the smaller ids): the same readings, and the same report
    import simulator

    rig = simulator.open_rig("plan-only", scene="paper", seed=7)
    try:
        fills, overloads = plan_campaign(rig, argparse.Namespace(masses=3, fills=3, overload_fills=0))
        template = fill_template(rig)
        alone = tmp_path / "alone.db"
        engine = make_engine(f"sqlite:///{alone}")
        jobs = benches.plan_jobs(fills, 2, seed=7, scene="paper", realtime=False, db_url=f"sqlite:///{alone}",
                                 campaign="alone", template=template)
        done: list[benches.FillDone] = []
        for job in reversed(jobs):
            benches.run_bench(job, engine, StopToken(), done.append)
        assert acquired(alone) == parallel
        _report(engine, benches.merge(done, False), rig, overloads, tmp_path / "figs")
    finally:
        simulator.close_rig("plan-only")
        engine.dispose()
    assert capsys.readouterr().out == out


def start_demo(tmp_path: Path, *extra: str, ignore_sigint: bool = False, **popen) -> tuple[subprocess.Popen, Path]:
    db = tmp_path / "demo.db"
    argv = [sys.executable, "-m", "daq", "demo", "--no-serve", "--db", f"sqlite:///{db}", "--out",
            str(tmp_path / "figs"), *extra]
    if ignore_sigint:  # as a shell starts a background job
        argv = ["/bin/sh", "-c", 'trap "" INT; exec "$@"', "sh", *argv]
    proc = subprocess.Popen(dies_with_parent(argv), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}, **popen)
    return proc, db


def bench_pids(proc: subprocess.Popen, n: int) -> tuple[dict[int, int], list[str]]:
    """Read stderr up to the n benches' start lines; return bench number -> pid, and the lines read."""
    pids, lines = {}, []
    for line in proc.stderr:
        lines.append(line)
        if " of " in line and "(rig 'demo-bench" in line:
            bench = int(line.split("bench ", 1)[1].split(" ", 1)[0])
            pids[bench] = int(line.split("pid ", 1)[1].split(")", 1)[0])
            if len(pids) == n:
                return pids, lines
    pytest.fail(f"the benches never started: {''.join(lines)}")


def query(db: Path, sql: str, *args):
    with closing(sqlite3.connect(db, timeout=10)) as conn:
        return conn.execute(sql, args).fetchall()


def wait_for_completed(db: Path, at_least: int, proc: subprocess.Popen, timeout_s: float = 120.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        try:
            if query(db, "select count(*) from runs where status = 'completed'")[0][0] >= at_least:
                return
        except sqlite3.OperationalError:
            pass  # tables not created yet
        time.sleep(0.02)
    pytest.fail(f"fewer than {at_least} fills completed in {timeout_s} s")


def by_rig(db: Path) -> dict[str, list[tuple[str, str | None]]]:
    out: dict[str, list[tuple[str, str | None]]] = {}
    for rig, status, reason in query(db, "select rigs.name, status, status_reason from runs join rigs on "
                                         "rigs.id = runs.rig_id order by runs.id"):
        out.setdefault(rig, []).append((status, reason))
    return out


@pytest.mark.slow
def test_ctrl_c_at_the_terminal_stops_every_bench_after_its_reading_and_keeps_every_fill(tmp_path) -> None:
    # Its own session, SIGINT ignored as a background job has it: Ctrl-C is then a SIGINT to the whole
    # process group, as a terminal sends it; each bench must see it once (a second would stop it at once).
    proc, db = start_demo(tmp_path, "--masses", "3", "--fills", "20", "--overload-fills", "0", "--benches", "2",
                          ignore_sigint=True, start_new_session=True)
    pids, _ = bench_pids(proc, 2)
    # the benches are out of the terminal's process group, so that its Ctrl-C reaches them once, by the parent
    assert all(os.getpgid(pid) not in (os.getpgid(proc.pid), proc.pid) for pid in pids.values())
    wait_for_completed(db, 4, proc)
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert "Traceback" not in err, err
    assert err.count("stopping after the current reading") == 1 and "stopping now" not in err
    runs = by_rig(db)
    assert sorted(runs) == ["sim:demo-bench1", "sim:demo-bench2"]
    for rig, fills in runs.items():
        *before, last = fills
        assert all(status == "completed" for status, _ in before), (rig, fills)
        # the fill in progress ended after its current reading, recorded; or the bench was between fills
        assert last[0] == "completed" or (last[0] == "aborted" and "SIGINT" in last[1]), (rig, last)
    assert sum(len(f) for f in runs.values()) < 60  # it did stop
    assert query(db, "PRAGMA integrity_check") == [("ok",)]
    assert proc.returncode == 0 and "## Summary" in out, err  # the fills stored are summarised


@pytest.mark.slow
def test_a_bench_that_dies_is_reported_and_its_open_run_marked_interrupted(tmp_path) -> None:
    proc, db = start_demo(tmp_path, "--masses", "3", "--fills", "4", "--overload-fills", "0", "--benches", "2")
    pids, _ = bench_pids(proc, 2)
    wait_for_completed(db, 2, proc)
    os.kill(pids[2], signal.SIGSTOP)  # frozen, so that what it had open is known when it is killed
    open_runs = query(db, "select runs.id from runs join rigs on rigs.id = runs.rig_id "
                          "where rigs.name = 'sim:demo-bench2' and status = 'running'")
    done = query(db, "select count(*) from runs join rigs on rigs.id = runs.rig_id "
                     "where rigs.name = 'sim:demo-bench2' and status = 'completed'")[0][0]
    os.kill(pids[2], signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert (f"bench 2 (pid {pids[2]}) died (killed by SIGKILL) after {done} of its 6 fills; "
            f"the other {6 - done} were not acquired") in err
    assert "1 bench(es) died" in err and "Traceback" not in err
    runs = by_rig(db)
    assert [s for s, _ in runs["sim:demo-bench1"]] == ["completed"] * 6  # the other bench went on to its end
    assert [s for s, _ in runs["sim:demo-bench2"]] == ["completed"] * done + ["interrupted"] * len(open_runs)
    if open_runs:
        assert f"; its open run {open_runs[0][0]} marked interrupted" in err


@pytest.mark.slow
def test_several_benches_are_refused_an_in_memory_store_and_the_default_takes_one(tmp_path, capsys) -> None:
    # each worker would open its own private in-memory database and its fills would vanish with it
    out = tmp_path / "o"
    assert main(["demo", "--no-serve", "--benches", "2", "--db", "sqlite://", "--out", str(out), *SMALL]) == 2
    err = capsys.readouterr().err
    assert "--benches 2: the store sqlite:// is in memory" in err and "Traceback" not in err
    assert main(["demo", "--no-serve", "--db", "sqlite://", "--out", str(out), *SMALL]) == 0
    captured = capsys.readouterr()
    assert "on 2 benches" not in captured.err and "## Summary" in captured.out
    assert "left out: only 0%" not in captured.out  # the fills were summarised, not lost


@pytest.mark.slow
def test_a_demo_stopped_by_sigterm_summarises_what_it_stored_and_does_not_serve(tmp_path) -> None:
    # asked to end during the campaign: the summary of the fills stored, then the end, not a server until Ctrl-C
    import socket

    with closing(socket.socket()) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    db = tmp_path / "demo.db"
    argv = [sys.executable, "-m", "daq", "demo", "--db", f"sqlite:///{db}", "--out", str(tmp_path / "figs"),
            "--port", str(port), "--masses", "3", "--fills", "20", "--overload-fills", "0", "--benches", "2"]
    proc = subprocess.Popen(dies_with_parent(argv), cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        bench_pids(proc, 2)
        wait_for_completed(db, 4, proc)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=120)
    finally:
        proc.kill()
    assert proc.returncode == 0 and "## Summary" in out, err
    assert "not serving" in err and "Traceback" not in err
    assert query(db, "select count(*) from runs where status = 'running'") == [(0,)]
