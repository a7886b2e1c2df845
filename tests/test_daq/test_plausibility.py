"""Plausibility as instrument software does it: only a bare plate is zeroed, a tare never hides a
load, and a mass the physics rules out (outside [-tol, M_t + Q + tol]) fails the run with its value.

All against the simulated rig through the real drivers (sim://); expected values come from what
was poured on the simulated plate, never from the procedure.
"""

from __future__ import annotations

import pytest

from daq.procedure.fill import run_fill
from daq.procedure.plan import FillPlan
from daq.rig.bench import open_sim_bench
from daq.store import RunStatus


class _Operator:
    """A careless operator: never empties the tube; pours ``pour_g`` whatever the plan says."""

    def __init__(self, rig, pour_g=None):
        self.rig, self.pour_g = rig, pour_g

    def empty_tube(self):
        pass

    def prepare_fill(self, mass_total_g, overload_g):
        self.rig.pour(self.pour_g if self.pour_g is not None else mass_total_g, overload_g)


def test_a_plate_still_carrying_beads_is_refused_and_not_zeroed(sim_rig, store):
    rig, bench = sim_rig("ideal")
    rig.pour(5.0, 0.0)  # 5 g: inside the balance's own zero range (2 % of 610 g), so Z alone would take it
    result = run_fill(FillPlan(mass_total_g=60.0, steps=2), bench.devices, store[1], clock=bench.clock,
                      operator=_Operator(rig))
    assert result.status is RunStatus.FAILED and "not bare" in result.reason, result.reason
    assert result.steps == []
    # the 5 g column is still on the plate and the balance still shows it (no zero, no tare)
    assert bench.devices.balance.read_stable_mass().mass_g > 2.0


def test_a_fill_heavier_than_planned_fails_before_any_lowering(sim_rig, store):
    rig, bench = sim_rig("ideal")
    start_um = bench.devices.stage.position_um()
    result = run_fill(FillPlan(mass_total_g=20.0, steps=2), bench.devices, store[1], clock=bench.clock,
                      operator=_Operator(rig, pour_g=60.0))  # --mass says 20 g, 60 g went in
    assert result.status is RunStatus.FAILED, result.reason
    assert "more than M_t + Q + tolerance = 20.5 g" in result.reason
    assert bench.devices.stage.position_um() == start_um  # nothing moved


def test_a_relaxed_mass_beyond_the_poured_load_fails_the_run_with_value_and_limit(sim_rig, store, tmp_path):
    scene = tmp_path / "drift.toml"  # the load cell's zero drifts by 20 g/h, and --mass is short
    scene.write_text('name = "runaway-zero"\nextends = "ideal"\n'
                     '[effects.drift]\nrate_g_per_h = 20.0\nwalk_g_per_sqrt_h = 0.0\n')
    rig, bench = sim_rig(str(scene))
    plan = FillPlan(mass_total_g=40.0, steps=20, density_plateau_g_cm3=0.0)
    result = run_fill(plan, bench.devices, store[1], clock=bench.clock, operator=_Operator(rig, pour_g=60.0))
    assert result.status is RunStatus.FAILED, result.reason
    assert "outside [-0.5, M_t + Q + 0.5 = 40.5] g" in result.reason
    value = float(result.reason.split("apparent mass ")[1].split(" g")[0])
    assert value > 40.5
    assert all(s.mass_apparent_g <= 40.5 for s in result.steps)  # the implausible step was not recorded


def test_a_tare_left_on_the_balance_is_cleared_at_connect(sim_rig):
    rig, bench = sim_rig("ideal")
    rig.pour(10.0, 0.0)
    bench.devices.balance.tare()  # someone pressed tare with 10 g of beads on the plate
    assert abs(bench.devices.balance.read_stable_mass().mass_g) < 0.01
    bench.devices.close()
    again = open_sim_bench(rig)
    try:
        assert again.devices.balance.read_stable_mass().mass_g == pytest.approx(
            rig.true_apparent_mass_g(10.0, 0.0, rig.scene.compaction.loose_density_g_cm3), abs=0.01)
    finally:
        again.devices.close()


def test_a_density_above_the_densest_packing_of_the_grains_fails_the_run(sim_rig, store):
    """Grains recorded as 1.8 g/cm3 cannot pack beyond 0.7405 x 1.8 = 1.333 g/cm3; the scene packs to ~1.5."""
    from daq.store.record import FillMetadata

    rig, bench = sim_rig("ideal")
    loose = rig.scene.compaction.loose_density_g_cm3
    assert loose > 1.34  # the premise: every step's density is above the wrongly recorded grains' limit
    plan = FillPlan(mass_total_g=40.0, steps=2, metadata=FillMetadata(bead_density_g_cm3=1.8))
    result = run_fill(plan, bench.devices, store[1], clock=bench.clock, operator=_Operator(rig))
    assert result.status is RunStatus.FAILED, result.reason
    assert "step 0: bulk density" in result.reason and "= 1.333 g/cm3" in result.reason
    assert result.steps == []
