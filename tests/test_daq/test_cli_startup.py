"""``daq`` starts lazily, yet every ``--help`` is complete.

What a command imports is checked in a fresh interpreter (``sys.modules`` after the command
ran); how long that takes is measured by ``benchmarks/bench_cli_startup.py``, not here.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from daq.cli import COMMANDS, build_parser, main

HEAVY = ("numpy", "scipy", "numba", "sqlalchemy", "models", "simulator", "service", "daq.procedure", "daq.store")


def _imported_by(*argv: str) -> set[str]:
    """The top-level modules (and daq subpackages) loaded by running ``daq ARGV`` in a new interpreter."""
    code = (
        "import json, sys\n"
        "from daq.cli import main\n"
        f"try:\n    main({list(argv)!r})\nexcept SystemExit:\n    pass\n"
        "sys.stdout = sys.__stdout__\n"
        "print('\\n' + json.dumps(sorted(sys.modules)))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    loaded = set(json.loads(out.splitlines()[-1]))
    return {name for name in loaded for heavy in HEAVY if name == heavy or name.startswith(heavy + ".")}


def test_top_level_help_loads_no_command():
    assert _imported_by("--help") == set()


def test_run_help_loads_neither_the_procedure_nor_the_store_nor_the_simulator():
    assert _imported_by("run", "--help") == set()


def test_run_help_lists_exactly_the_simulators_builtin_scenes(capsys):
    import simulator

    shown = _help(capsys, "run").split("a built-in scene (", 1)[1].split(")", 1)[0]
    assert set(" ".join(shown.split()).split(", ")) == set(simulator.BUILTIN_SCENES)


@pytest.mark.parametrize("model", [["janssen", "--K", "0.8"], ["ife", "--phi", "25deg"],
                                   ["empirical", "--m-inf", "50g", "--m-b", "5g"]])
def test_closed_form_predict_loads_no_numpy_and_no_solver(model):
    loaded = _imported_by("predict", "--model", *model, "--density", "1.5", "--mass", "10g", "--json")
    assert {name for name in loaded if not name.startswith("models")} == set(), sorted(loaded)
    assert not {"models.osl.solver", "models.ife.moc", "models.elastic.model", "models.fitting"} & loaded


OSL_ROW_1 = ("predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03", "--density", "1.51", "--mass", "10g",
             "50g", "120g")


def _run_fresh(*argv: str) -> tuple[str, set[str]]:
    """(stdout of ``daq ARGV``, every module it loaded), in a new interpreter."""
    code = (
        "import io, json, sys, contextlib\n"
        "from daq.cli import main\n"
        "out = io.StringIO()\n"
        f"with contextlib.redirect_stdout(out):\n    main({list(argv)!r})\n"
        "print(json.dumps([out.getvalue(), sorted(sys.modules)]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    printed, loaded = json.loads(out.splitlines()[-1])
    return printed, set(loaded)


def test_a_single_osl_predict_is_answered_by_the_table_in_plain_python(monkeypatch):
    # the rigs' wall friction (22 deg, the default) and the default resolution: the table, read without numpy
    printed, loaded = _run_fresh(*OSL_ROW_1, "--json")
    assert "models.osl.table_floats" in loaded
    assert not {"numpy", "numba", "scipy", "models.osl.solver", "models.osl.tabulated"} & loaded, sorted(loaded)
    got = json.loads(printed)
    assert got["derived"]["osl_pure_python"] == 1.0 and got["derived"]["osl_table"] == 1.0
    # the reference: the numpy path (with numpy loaded in this process, models.predict takes it), the table's
    # (this process may have loaded the compiled march, which would answer curves by default)
    import numpy  # noqa: F401

    import models
    from models.osl import tabulated

    monkeypatch.setattr(tabulated, "CURVES", "always")

    ref = models.predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[10.0, 50.0, 120.0],
                         density_g_cm3=1.51, diameter_cm=38000.0 * 1e-4, phi_w_deg=22.0)  # as the CLI passes it
    assert ref.derived["osl_pure_python"] == 0.0
    assert [p["mass_apparent_g"] for p in got["points"]] == pytest.approx(ref.mass_apparent_g.tolist(), rel=1e-13)
    assert [p["converged"] for p in got["points"]] == ref.converged.tolist()
    assert got["valid_up_to_mass_total_g"] == pytest.approx(ref.valid_up_to_mass_total_g, rel=1e-12)
    assert got["warnings"] == list(ref.warnings) and got["m_inf_g"] == ref.m_inf_g


def test_the_printed_table_of_a_plain_python_osl_predict_is_the_numpy_paths():
    printed, loaded = _run_fresh(*OSL_ROW_1)
    assert "numpy" not in loaded
    # the same command where numpy is loaded first (so the numpy path answers)
    code = ("import io, contextlib, numpy\nfrom daq.cli import main\nout = io.StringIO()\n"
            f"with contextlib.redirect_stdout(out):\n    main({list(OSL_ROW_1)!r})\nprint(out.getvalue(), end='')\n")
    ref = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert printed == ref and "converged below" in printed


def test_a_single_osl_predict_with_an_overload_uses_numpy_without_numba():
    # an overload's tension check needs the march's stress field: the numpy path (the table, then one march)
    printed, loaded = _run_fresh(*OSL_ROW_1, "--overload", "20g", "--json")
    assert "numpy" in loaded and "models.osl.tabulated" in loaded
    assert not {"numba", "scipy", "models.osl.lattice"} & loaded, sorted(loaded)
    assert json.loads(printed)["derived"]["osl_pure_python"] == 0.0


def test_a_single_osl_predict_the_table_does_not_hold_marches_without_numba():
    loaded = _imported_by("predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03", "--density", "1.51",
                          "--phi-w", "25deg", "--mass", "10g", "50g", "--json")
    assert "numpy" in loaded and "models.osl.lattice_numpy" in loaded  # it did march
    assert not {"numba", "scipy", "models.osl.lattice"} & loaded, sorted(loaded)


def _help(capsys, *argv: str) -> str:
    with pytest.raises(SystemExit) as exit_:
        main([*argv, "--help"])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def test_the_command_list_matches_each_commands_own_help():
    full = build_parser()
    [sub] = [a for a in full._subparsers._group_actions]  # the one subparsers action
    listed = {a.dest: a.help for a in sub._choices_actions}
    assert listed == {name: help_text for name, (_, help_text) in COMMANDS.items()}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_commands_help_is_complete(capsys, command):
    # the reference: the same command's help from the parser with every command built
    full = build_parser()
    [sub] = [a for a in full._subparsers._group_actions]
    expected = sub.choices[command].format_help()
    assert _help(capsys, command) == expected
    assert "--" in expected or command in ("show",)  # it lists options, not just a usage line


def test_the_top_levels_help_before_a_command_still_lists_every_command(capsys):
    # a command's run builds its own parser only; the top level's help, wherever it is asked, lists them all
    with pytest.raises(SystemExit):
        main(["--help"])
    listing = capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--help", "predict"])
    assert capsys.readouterr().out == listing and all(name in listing for name in COMMANDS)
    assert main(["--debug", "predict", "--model", "janssen", "--K", "0.6", "--density", "1.5", "--mass", "10g"]) == 0
    assert "9.286" in capsys.readouterr().out


def test_a_submodule_is_still_an_attribute_of_models_in_a_fresh_interpreter():
    code = "import models; print(len(models.table1.TABLE1) > 0, callable(models.predict), hasattr(models, 'nope'))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["True", "True", "False"]


def test_run_help_lists_every_scene_file_the_simulator_ships(capsys):
    from pathlib import Path

    import simulator

    shipped = sorted(p.stem for p in (Path(simulator.__file__).parent / "scenes" / "files").glob("*.toml"))
    listed = "".join(_help(capsys, "run").split())  # wrapped help (even at a hyphen): compare without spaces
    assert len(shipped) >= 4 and all(f"{name}," in listed or f"{name})" in listed for name in shipped)
