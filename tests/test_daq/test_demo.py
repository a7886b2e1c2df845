"""`daq demo` end to end on a small campaign, its bad-input paths, and the campaign helpers."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from daq.cli import main
from daq.procedure.campaign import FillSpec, series
from daq.store import Run, make_engine


@pytest.mark.slow
def test_small_demo_acquires_summarises_and_plots(tmp_path, capsys) -> None:
    db = f"sqlite:///{tmp_path / 'demo.db'}"
    figs = tmp_path / "figs"  # an earlier campaign's figures (another density), and a file of the user's
    figs.mkdir()
    earlier = [figs / f"{name}_rho1.470.{fmt}" for name in ("fig1_ensemble", "fig2_overload") for fmt in ("svg", "png")]
    for path in earlier:
        path.write_text("an earlier campaign's figure")
    (figs / "notes.txt").write_text("kept")
    code = main(["demo", "--masses", "3", "--fills", "3", "--overload-fills", "1", "--no-serve", "--seed", "3",
                 "--db", db, "--out", str(tmp_path / "figs")])
    out, err = capsys.readouterr()
    assert code == 0, err
    # 3 masses x 3 fills + 3 overloads x 8 small masses x 1 fill, every one a completed run in the store
    with Session(make_engine(db)) as s:
        assert s.scalar(select(func.count()).select_from(Run).where(Run.status == "completed")) == 9 + 24
        assert s.scalar(select(func.count()).select_from(Run).where(Run.overload_g > 0)) == 24
    assert "## Summary" in out and "simulated truth: OSL" in out
    for label in ("IFE", "Janssen", "OSL", "empirical"):
        assert f"\n  {label}" in out
    assert "95% likelihood region" in out and "## What accuracy costs in lab time" in out
    svgs = sorted((tmp_path / "figs").glob("*.svg"))
    assert [p.name.split("_rho")[0] for p in svgs] == ["fig1_ensemble", "fig2_overload"]
    for path in svgs:
        assert ET.parse(path).getroot().tag.endswith("svg")
    assert all(p.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in svgs)
    # the folder holds this campaign's figures only: the earlier ones are gone, the user's file is not
    assert not any(p.exists() for p in earlier) and (figs / "notes.txt").read_text() == "kept"
    assert sorted(p.name for p in figs.iterdir()) == sorted([*(p.name for p in svgs),
                                                             *(p.with_suffix(".png").name for p in svgs), "notes.txt"])
    assert "removed 4 figure file(s) of an earlier campaign" in err
    assert "fills completed, 0 failed" in err


@pytest.mark.parametrize("argv, message", [
    (["--masses", "1"], "--masses=1 is outside [3, 40]"),
    (["--fills", "x"], "--fills='x' is not a whole number"),
    (["--scene", "no-such-scene"], "--scene 'no-such-scene'"),
    (["--port", "70000"], "--port 70000 is outside 1..65535"),
    (["--benches", "0"], "--benches=0 is outside [1, 16] benches"),
])
def test_bad_demo_input_is_one_line_exit_2(tmp_path, capsys, argv, message) -> None:
    code = main(["demo", "--no-serve", "--db", f"sqlite:///{tmp_path / 'x.db'}", *argv])
    _, err = capsys.readouterr()
    assert code == 2 and message in err and err.count("\n") == 1


def test_a_series_repeats_each_mass_in_turn() -> None:
    assert series([10.0, 20.0], 2, 5.0) == [FillSpec(10.0, 5.0), FillSpec(10.0, 5.0), FillSpec(20.0, 5.0),
                                            FillSpec(20.0, 5.0)]
