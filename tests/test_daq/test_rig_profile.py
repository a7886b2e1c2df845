"""Rig profiles: the TOML writer read back by tomllib, ``daq rig add|list|show|remove|default`` on
real files in a temporary directory, and ``daq run`` on a default sim:// profile, end to end."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from daq.cli import main
from daq.rig import profile
from daq.rig.profile import RigFile, RigProfile

SIM = {"balance": "sim://prof/balance?scene=ideal&seed=4", "stepper": "sim://prof/stepper?scene=ideal&seed=4",
       "tapper": "sim://prof/tapper?scene=ideal&seed=4"}


def daq(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def rig_file(tmp_path, monkeypatch):
    path = tmp_path / "conf" / "rigs.toml"
    monkeypatch.setenv("SILOLAB_RIG_FILE", str(path))
    return path


# --- the file ---------------------------------------------------------------------------------

@given(st.text())
def test_any_string_is_written_as_toml_that_reads_back_the_same(text):
    assert tomllib.loads(f"k = {profile._toml_value(text)}")["k"] == text


@given(st.floats(allow_nan=False, allow_infinity=False) | st.integers(-(2**63), 2**63 - 1))
def test_any_finite_number_reads_back_exactly(number):
    value = tomllib.loads(f"k = {profile._toml_value(number)}")["k"]
    assert value == number and type(value) is type(number)


@pytest.mark.parametrize("bad", [math.inf, math.nan, True, None, [1]])
def test_the_writer_refuses_what_it_cannot_write(bad):
    with pytest.raises(TypeError):
        profile._toml_value(bad)


def test_a_file_of_profiles_round_trips(tmp_path):
    rigs = RigFile({}).with_rig(RigProfile("bench1", "/dev/ttyUSB0", "/dev/ttyACM0", "/dev/ttyACM1", 3.8, 22.0))
    rigs = rigs.with_rig(RigProfile("win-1", "COM3", 'C:\\ports\\"odd"', "loop://?a=1&b=é", 5.25))
    path = tmp_path / "sub" / "rigs.toml"
    profile.save(rigs, path)
    assert profile.load(path) == rigs and rigs.default == "bench1"
    assert list(tmp_path.glob("sub/.*")) == []  # no temporary file left beside it


@pytest.mark.parametrize("env, expected", [
    ({"SILOLAB_RIG_FILE": "/x/mine.toml", "XDG_CONFIG_HOME": "/c"}, "/x/mine.toml"),
    ({"XDG_CONFIG_HOME": "/c", "HOME": "/h"}, "/c/silolab/rigs.toml"),
    ({"HOME": "/h"}, "/h/.config/silolab/rigs.toml"),
])
def test_where_the_file_is(env, expected):
    assert profile.rig_file_path(env) == Path(expected)


@pytest.mark.parametrize("text, message", [
    ("default = \n", "is not valid TOML"),
    ('[rigs.b]\nbalance = "a"\nstepper = "b"\n', "missing ['tapper']"),
    ('[rigs.b]\nbalance = "a"\nstepper = "b"\ntapper = "c"\nbaud = 9600\n', "unknown key(s) ['baud']"),
    ('[rigs.b]\nbalance = "a"\nstepper = "b"\ntapper = "c"\ndiameter_cm = "3.8"\n',
     "diameter_cm='3.8' is not a number"),
    ('[rigs.b]\nbalance = "a"\nstepper = "b"\ntapper = "c"\ndiameter_cm = 0\n', "diameter_cm=0 is outside [0.1"),
    ('default = "c"\n[rigs.b]\nbalance = "a"\nstepper = "b"\ntapper = "c"\n', "default = 'c' names no [rigs.c]"),
    ('colour = "red"\n', "unknown key(s) ['colour']"),
])
def test_a_bad_file_is_one_line_naming_file_and_key(capsys, rig_file, text, message):
    rig_file.parent.mkdir(parents=True)
    rig_file.write_text(text)
    code, out, err = daq(capsys, "rig", "list")
    assert code == 2 and err.count("\n") == 1 and str(rig_file) in err and message in err, err


# --- daq rig ----------------------------------------------------------------------------------

def test_add_list_show_default_remove(capsys, rig_file):
    code, out, err = daq(capsys, "rig", "list")
    assert code == 0 and "no rig profiles" in out and not rig_file.exists()
    add = ["rig", "add", "bench1", "--balance", "/dev/ttyUSB0", "--stepper", "/dev/ttyACM0", "--tapper",
           "/dev/ttyACM1", "--diameter", "38mm", "--phi-w", "22deg"]
    assert daq(capsys, *add)[0] == 0
    # the file is plain TOML in the documented shape
    assert tomllib.loads(rig_file.read_text()) == {"default": "bench1", "rigs": {"bench1": {
        "balance": "/dev/ttyUSB0", "stepper": "/dev/ttyACM0", "tapper": "/dev/ttyACM1", "diameter_cm": 3.8,
        "phi_w_deg": 22.0}}}
    assert daq(capsys, "rig", "add", "bench2", "--balance", "a", "--stepper", "b", "--tapper", "c")[0] == 0
    code, out, _ = daq(capsys, "rig", "list", "--json")
    listed = json.loads(out)
    assert listed["default"] == "bench1" and sorted(listed["rigs"]) == ["bench1", "bench2"]
    assert listed["rigs"]["bench2"] == {"balance": "a", "stepper": "b", "tapper": "c", "diameter_cm": 3.8}

    code, out, err = daq(capsys, *add)
    assert code == 2 and "exists" in err and "--replace" in err
    assert daq(capsys, *add[:-2], "--phi-w", "25deg", "--replace")[0] == 0
    assert json.loads(daq(capsys, "rig", "show", "--json")[1])["phi_w_deg"] == 25.0  # the default rig

    assert daq(capsys, "rig", "default", "bench2")[0] == 0
    assert json.loads(daq(capsys, "rig", "show", "--json")[1])["name"] == "bench2"
    code, out, _ = daq(capsys, "rig", "remove", "bench2")
    assert code == 0 and "no default rig now" in out
    code, out, _ = daq(capsys, "rig", "list")
    assert out.split()[:2] == ["bench1", "balance"]  # listed, not marked default
    code, _, err = daq(capsys, "rig", "show")
    assert code == 2 and "no default rig" in err


@pytest.mark.parametrize("extra, message", [
    (["--diameter", "0cm"], "--diameter diameter_cm=0.0 is outside [0.1"),
    (["--diameter", "20m"], "--diameter diameter_cm=2000.0 is outside [0.1, 1000] cm"),
    (["--phi-w", "95deg"], "--phi-w phi_w_deg=95.0 is outside (0, 90) deg"),
    (["--phi-w", "-5deg"], "--phi-w phi_w_deg=-5.0 is outside"),
    (["--diameter", "38"], "has no unit"),
])
def test_bad_add_input_is_one_line_and_writes_nothing(capsys, rig_file, extra, message):
    code, out, err = daq(capsys, "rig", "add", "b", "--balance", "a", "--stepper", "b", "--tapper", "c", *extra)
    assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not rig_file.exists()


def test_a_rig_name_must_be_a_plain_key(capsys, rig_file):
    code, _, err = daq(capsys, "rig", "add", "my rig", "--balance", "a", "--stepper", "b", "--tapper", "c")
    assert code == 2 and "'my rig'" in err and not rig_file.exists()


def test_unknown_profile_names_the_known_ones(capsys, rig_file):
    daq(capsys, "rig", "add", "bench1", "--balance", "a", "--stepper", "b", "--tapper", "c")
    for argv in (["rig", "show", "nope"], ["rig", "remove", "nope"], ["rig", "default", "nope"]):
        code, _, err = daq(capsys, *argv)
        assert code == 2 and "no rig profile 'nope' (profiles: bench1)" in err, err


# --- daq run on a profile --------------------------------------------------------------------

RUN = ["run", "--taps", "2", "--lower", "30um", "--mass", "50g", "--steps", "2", "--json"]


def test_run_on_the_default_sim_profile_records_the_profile(capsys, rig_file, tmp_path):
    db = f"sqlite:///{tmp_path / 'runs.db'}"
    assert daq(capsys, "rig", "add", "simbench", *[f"--{d}={u}" for d, u in SIM.items()], "--phi-w", "21deg")[0] == 0
    code, out, err = daq(capsys, *RUN, "--db", db)  # no device flag at all: the default rig
    assert code == 0, err
    run_id = json.loads(out)["run_id"]
    record = json.loads(daq(capsys, "show", str(run_id), "--db", db, "--json")[1])
    assert record["rig"]["name"] == "simbench" and record["phi_w_deg"] == 21.0
    assert record["config"]["rig_profile"] == {"name": "simbench", "file": str(rig_file), **SIM,
                                               "diameter_cm": 3.8, "phi_w_deg": 21.0}
    # explicit flags win over the profile, and the run says which were given
    code, out, err = daq(capsys, *RUN, "--db", db, "--phi-w", "23deg", "--rig", "simbench")
    assert code == 0, err
    record = json.loads(daq(capsys, "show", str(json.loads(out)["run_id"]), "--db", db, "--json")[1])
    assert record["phi_w_deg"] == 23.0 and record["config"]["rig_profile"]["overridden"] == ["--phi-w"]


def test_run_without_flags_or_profile_says_how_to_make_one(capsys, rig_file, tmp_path):
    code, _, err = daq(capsys, *RUN, "--db", f"sqlite:///{tmp_path / 'never.db'}")
    assert code == 2 and "daq rig add" in err and "--sim SCENE" in err, err
    code, _, err = daq(capsys, *RUN, "--rig", "nope", "--db", f"sqlite:///{tmp_path / 'never.db'}")
    assert code == 2 and "no rig profile 'nope'" in err, err


def test_three_device_flags_need_no_rig_file(capsys, rig_file, tmp_path):
    rig_file.parent.mkdir(parents=True)
    rig_file.write_text("this is not TOML\n")
    code, _, err = daq(capsys, *RUN, "--balance", "/nonexistent/tty0", "--stepper", "/nonexistent/tty1",
                       "--tapper", "/nonexistent/tty2", "--yes", "--db", f"sqlite:///{tmp_path / 'x.db'}")
    assert code == 1 and "/nonexistent/tty0" in err and "rig file" not in err, err  # the port, not the profile
    code, _, err = daq(capsys, *RUN, "--db", f"sqlite:///{tmp_path / 'x.db'}")  # a profile is needed: said so
    assert code == 2 and str(rig_file) in err and "not valid TOML" in err, err
