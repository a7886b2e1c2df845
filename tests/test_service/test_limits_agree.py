"""``daq run`` and ``POST /runs`` refuse the same values of the run record, in the same words.

Both take their ranges from ``daq.store.record``; here each range end of every field that both
accept is tried on both: the end itself (accepted where the end is closed) and a value just
beyond it (refused, the message naming the field and the range with its unit).  The CLI is
stopped right after its plan is checked by a ``--db`` URL it refuses, so that nothing opens.
"""

from __future__ import annotations

import itertools

import pytest

from daq.cli import main
from daq.store.plausibility import DENSEST_PACKING_FRACTION, LOOSEST_PACKING_FRACTION
from daq.store.record import RUN, STEP_FIELDS, Limit, limit_of
from daq.store.schema import Run
from service.schemas import RunCreate, RunRead, StepCreate, StepRead
from tests.test_service.conftest import AUTH

# record field -> the `daq run` flag and the unit its value is written in
FLAGS = {"mass_total_g": ("--mass", "g"), "overload_g": ("--overload", "g"), "diameter_cm": ("--diameter", "cm"),
         "bead_density_g_cm3": ("--bead-density", "g/cm3"), "bead_diameter_mm": ("--bead-diameter", "mm"),
         "phi_w_deg": ("--phi-w", "deg"), "phi_deg": ("--phi", "deg")}
# taps_per_step and lower_um are narrower in `daq run` on purpose (the tapper's TAP 1..200, a
# lowering that moves): tests/test_daq/test_record.py checks they lie inside the record's ranges.
# The step is possible for every M_t and Q in range (M_e 0 g) and for grains of any density down to
# 0.014 g/cm3 (daq.store.plausibility: a bulk density at most 0.7405 x the grains'), so that the
# edges probed here are the record's ranges alone.
RUN_BASE = {"client_id": "edge", "mass_total_g": 50.0, "diameter_cm": 3.8,
            "steps": [{"density_g_cm3": 0.01, "mass_apparent_g": 0.0}]}
CLI_BASE = ["run", "--sim", "ideal", "--taps", "5", "--lower", "30um", "--db", "nosuch://stop-after-the-plan"]


def _probes(limit: Limit) -> list[tuple[float, bool]]:
    """(value, accepted) at and just beyond each end of ``limit``."""
    probes = []
    for end, open_, outward in ((limit.low, limit.low_open, -1), (limit.high, limit.high_open, +1)):
        step = max(abs(end), 1.0) * 1e-3
        probes += [(end, not open_), (end + outward * step, False), (end - outward * step, True)]
    return probes


CASES = [(name, value, accepted) for name in FLAGS for value, accepted in _probes(limit_of(RUN, name))]


def test_every_field_both_take_is_tried():
    assert {name for name, q in RUN.items() if q.limit is not None} - set(FLAGS) == {
        "taps_per_step", "lower_um", "steps_planned"}


@pytest.mark.parametrize(("name", "value", "accepted"), CASES,
                         ids=[f"{n}={v:g}-{'ok' if a else 'refused'}" for n, v, a in CASES])
def test_cli_and_service_refuse_the_same_values_in_the_same_words(capsys, client, name, value, accepted):
    limit, (flag, unit) = limit_of(RUN, name), FLAGS[name]
    code = main([*CLI_BASE, f"{flag}={value!r}{unit}"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    body = {**RUN_BASE, name: value, "client_id": f"edge-{next(_ids)}"}
    r = client.post("/runs", json=body, headers=AUTH)
    if accepted:
        assert "--db:" in err  # the plan took it; the CLI stopped at the store URL
        step_density = RUN_BASE["steps"][0]["density_g_cm3"]
        if name == "bead_density_g_cm3" and not (LOOSEST_PACKING_FRACTION * value <= step_density
                                                 <= DENSEST_PACKING_FRACTION * value):
            # the base step's bulk density (0.01 g/cm3) is impossible for these grains, denser than their
            # densest packing or looser than their loosest: in range, yet the upload's step is refused
            # (daq run refuses the step it measures the same way)
            assert r.status_code == 422 and r.json()["detail"][0]["type"] == "implausible", r.text
            return
        assert r.status_code == 201, r.text
        return
    assert f"{flag} {name}=" in err and f"is outside {limit.range_text}" in err, err
    assert r.status_code == 422, r.text
    [item] = r.json()["detail"]
    assert item["loc"] == ["body", name]
    assert item["msg"] == f"{name}={value!r} is outside {limit.range_text}"


_ids = itertools.count()


def test_the_upload_and_read_models_carry_the_records_field_names():
    assert list(StepRead.model_fields) == list(STEP_FIELDS)
    assert set(StepCreate.model_fields) == set(STEP_FIELDS) - {"step_index"}
    assert set(RunCreate.model_fields) - {"client_id", "status", "status_reason", "started_at_utc", "ended_at_utc",
                                          "steps"} <= set(RUN)
    assert set(RunRead.model_fields) - {"steps", "events", "n_steps", "density_min_g_cm3", "density_max_g_cm3"} \
        <= {c.name for c in Run.__table__.columns}
