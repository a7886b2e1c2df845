"""A column that changes under a fill, through the real drivers against the simulator (sim://).

The changes are the operator's (a second pour, grains added: scene effect ``second_pour`` or the
rig's ``pour``/``add_grains`` called mid-run) or the balance's (scene effect ``drift``).  What the
tests expect comes from the scene (the drift rate it sets, g/h) and from closed forms (densest
and loosest packing times the grains' density), never from the checks themselves.
"""

from __future__ import annotations

import json
import re
import statistics

import pytest
from sqlalchemy import select
from sqlalchemy.orm import Session

from daq.procedure.fill import run_fill
from daq.procedure.plan import FillMetadata, FillPlan, RelaxCriterion
from daq.store import Run, RunEvent, RunStatus, Step

GLASS = FillMetadata(bead_density_g_cm3=2.6)  # the scenes' beads (rig.grain_density_g_cm3)
PLAN = FillPlan(mass_total_g=60.0, taps_per_step=2, lower_um=30, steps=6, density_plateau_g_cm3=0.0, metadata=GLASS)


def scene(tmp_path, base: str, body: str) -> str:
    path = tmp_path / "scene.toml"
    path.write_text(f'extends = "{base}"\n{body}', encoding="utf-8")
    return str(path)


def fill(bench, writer, plan=PLAN, **kw):
    return run_fill(plan, bench.devices, writer, clock=bench.clock, operator=bench.operator, **kw)


def events(engine, run_id: int) -> dict[str, list[dict]]:
    with Session(engine) as s:
        rows = s.scalars(select(RunEvent).where(RunEvent.run_id == run_id)).all()
        out: dict[str, list[dict]] = {}
        for row in rows:
            if row.kind in ("column_check", "balance_drift"):
                out.setdefault(row.kind, []).append(json.loads(row.detail))
        return out


def stored_steps(engine, run_id: int) -> int:
    with Session(engine) as s:
        return len(s.scalars(select(Step).where(Step.run_id == run_id)).all())


def at_phase(phase: str, step: int, action):
    """A progress callback that does ``action`` once, when the fill enters ``phase`` of ``step``."""
    done = []

    def progress(event):
        if event.phase == phase and event.step_index == step and not done:
            done.append(True)
            action()
    return progress


@pytest.mark.slow  # about 3 s: the relaxations of a paper fill, and the second pour's
def test_pouring_the_fill_twice_fails_the_run_and_names_the_step(sim_rig, store, tmp_path):
    # the case: a second 'pour 60g' 20 s into a fill of 60 g
    _, bench = sim_rig(scene(tmp_path, "paper", "[effects.second_pour]\nafter_s = 20.0\nmass_g = 60.0\n"
                                                "empty_first = true\n"))
    engine, writer, _ = store
    result = fill(bench, writer)
    assert result.status is RunStatus.FAILED
    assert "the column changed under the fill" in result.reason and "M_e jumped" in result.reason
    k = int(re.search(r"step (\d+):", result.reason).group(1))
    assert stored_steps(engine, result.run_id) == k  # the steps before it are kept, it is not recorded
    with Session(engine) as s:
        assert s.get(Run, result.run_id).status == "failed"
    [stored] = events(engine, result.run_id)["column_check"]
    assert (stored["step_index"], stored["check"]) == (k, "mass_rise")


def test_grains_added_during_the_taps_show_as_a_height_that_rose(sim_rig, store):
    rig, bench = sim_rig("paper", seed=1)
    engine, writer, _ = store
    result = fill(bench, writer, progress=at_phase("height", 2, lambda: rig.add_grains(20.0)))
    assert result.status is RunStatus.FAILED and "step 2: the column changed" in result.reason
    assert "height rose after taps" in result.reason
    assert stored_steps(engine, result.run_id) == 2
    assert events(engine, result.run_id)["column_check"][0]["check"] == "height"


def test_grains_added_before_the_first_height_make_the_column_looser_than_its_grains_allow(sim_rig, store):
    rig, bench = sim_rig("paper", seed=2)
    # 60 g + 30 g in the tube, counted as 60 g: about 1.53 x 60 / 90 = 1.02 g/cm3 < 0.50 x 2.6 = 1.30 g/cm3
    result = fill(bench, store[1], progress=at_phase("height", 0, lambda: rig.add_grains(30.0)))
    assert result.status is RunStatus.FAILED and "step 0: bulk density" in result.reason
    assert "below the loosest packing" in result.reason and "1.3 g/cm3" in result.reason


def test_a_smaller_second_pour_makes_the_column_denser_than_its_grains_allow(sim_rig, store):
    rig, bench = sim_rig("paper", seed=3)
    # the 'pour 30g' mid-run: 30 g poured afresh, counted as 60 g -> about 2 x 1.5 g/cm3,
    # above pi / (3 sqrt 2) x 2.6 = 1.925 g/cm3
    result = fill(bench, store[1], progress=at_phase("height", 3, lambda: rig.pour(30.0)))
    assert result.status is RunStatus.FAILED and "step 3: bulk density" in result.reason
    assert "exceeds the densest packing" in result.reason


# The drift is read on the late half of each relaxation: on 'paper' (relaxation tau 5 s) that needs the
# default 60 s timeout, so that the late half starts six relaxation times after the lowering.
@pytest.mark.parametrize(("base", "rate_g_per_h", "timeout_s"), [("ideal", 25.0, 20.0), ("paper", -25.0, 60.0)])
def test_a_drifting_balance_completes_with_a_warning_naming_the_drift_and_the_steps(sim_rig, store, tmp_path,
                                                                                    base, rate_g_per_h, timeout_s):
    _, bench = sim_rig(scene(tmp_path, base, f"[effects.drift]\nrate_g_per_h = {rate_g_per_h}\n"
                                             "walk_g_per_sqrt_h = 0.0\n"))
    engine, writer, _ = store
    plan = FillPlan(mass_total_g=60.0, taps_per_step=2, lower_um=30, steps=4, density_plateau_g_cm3=0.0,
                    metadata=GLASS, relax=RelaxCriterion(timeout_s=timeout_s))
    notes = []
    result = fill(bench, writer, plan, progress=lambda e: notes.append(e.note) if e.phase == "relax" else None)
    assert result.status is RunStatus.COMPLETED, result.reason
    assert not any(s.relaxed for s in result.steps)  # 25 g/h is 0.014 g per 2 s window, above its 0.01 g
    [warning] = [w for w in result.warnings if "balance drift" in w]
    assert float(re.search(r"drift ([-+][\d.]+) g/h", warning).group(1)) == pytest.approx(rate_g_per_h, abs=1.0)
    assert "step(s) 0, 1, 2, 3" in warning
    with Session(engine) as s:
        assert "balance drift" in s.get(Run, result.run_id).status_reason
    [stored] = events(engine, result.run_id)["balance_drift"]
    assert stored["steps"] == [0, 1, 2, 3] and stored["rate_g_per_h"] == pytest.approx(rate_g_per_h, abs=1.0)
    # the progress line said why each step waited: M_e still moving at about the drift, 25 g/h = 0.417 g/min
    # (the median of the last 20 notes: one 2 s window's slope carries the balance noise)
    rates = [float(m.group(1)) for n in notes[-20:] if (m := re.search(r"M_e still moving ([\d.]+) g/min", n))]
    assert len(rates) >= 10 and statistics.median(rates) == pytest.approx(abs(rate_g_per_h) / 60.0, rel=0.15)


@pytest.mark.slow  # about 6 s: three paper relaxations, simulated
def test_a_balance_drifting_up_under_a_relaxing_column_is_measured_on_the_bare_plate(sim_rig, store, tmp_path):
    # 'paper' relaxes M_e downwards after each lowering (tau 5 s); a balance drifting up at 25 g/h
    # cancels part of that in the slope, and with a relaxation tolerance of 0.05 g per 2 s window the
    # later steps relax (the first, just after the pour, may time out): the relaxations show no drift, which
    # takes two timed-out steps of one sign.  The bare plate, read after its zero, does.
    _, bench = sim_rig(scene(tmp_path, "paper", "[effects.drift]\nrate_g_per_h = 25.0\nwalk_g_per_sqrt_h = 0.0\n"))
    engine, writer, _ = store
    plan = FillPlan(mass_total_g=60.0, taps_per_step=2, lower_um=30, steps=3, density_plateau_g_cm3=0.0,
                    metadata=GLASS, relax=RelaxCriterion(tolerance_g=0.05, timeout_s=20.0))
    result = fill(bench, writer, plan)
    assert result.status is RunStatus.COMPLETED, result.reason
    assert sum(not s.relaxed for s in result.steps) <= 1  # the relaxations hid it
    [warning] = [w for w in result.warnings if "balance drift" in w]
    assert "on the bare plate" in warning and "step(s) 0, 1, 2" in warning
    # the scene's 25 g/h, from 8 readings of the bare plate over 4 s
    assert float(re.search(r"drift ([-+][\d.]+) g/h", warning).group(1)) == pytest.approx(25.0, rel=0.3)


@pytest.mark.parametrize("seed", [0, 5, 11, 23])
def test_a_normal_paper_fill_raises_no_false_warning(sim_rig, store, seed):
    _, bench = sim_rig("paper", seed=seed)
    engine, writer, _ = store
    result = fill(bench, writer, FillPlan(mass_total_g=60.0, taps_per_step=2, lower_um=30, steps=10,
                                          density_plateau_g_cm3=0.0, metadata=GLASS))
    assert result.status is RunStatus.COMPLETED, result.reason
    assert result.warnings == [] and len(result.steps) == 10
    assert events(engine, result.run_id) == {}
