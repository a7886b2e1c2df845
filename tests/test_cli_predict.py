"""`daq predict`: the JSON contract for scripts, and every bad-input path (exit 2, one line)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.cli import main
from daq.cli.predict import dumps
from models import predict


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_contract(capsys) -> None:
    code, out, err = _run(capsys, "predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03", "--phi-w",
                          "22deg", "--density", "1.51", "--diameter", "3.8cm", "--mass", "10g", "50g", "0.12kg",
                          "--overload", "20g", "--json")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert {"model", "m_inf_g", "points", "warnings"} <= set(doc)
    assert doc["model"] == "osl" and round(doc["m_inf_g"], 1) == 52.9
    assert [p["mass_total_g"] for p in doc["points"]] == [10.0, 50.0, 120.0]
    assert all(p["overload_g"] == 20.0 and isinstance(p["converged"], bool) for p in doc["points"])
    expected = predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[10, 50, 120], overload_g=20,
                       density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22)
    assert [p["mass_apparent_g"] for p in doc["points"]] == pytest.approx(list(expected.mass_apparent_g))


def test_units_as_people_write_them(capsys) -> None:
    a = json.loads(_run(capsys, "predict", "--model", "janssen", "--K", "0.65", "--density", "1.51g/cm3",
                        "--diameter", "38mm", "--phi-w", "22 deg", "--mass", "0.05kg", "--json")[1])
    b = json.loads(_run(capsys, "predict", "--model", "janssen", "--K", "0.65", "--density", "1.51",
                        "--mass", "50g", "--json")[1])
    assert a["points"][0]["mass_apparent_g"] == pytest.approx(b["points"][0]["mass_apparent_g"], rel=1e-12)


@pytest.mark.parametrize("argv, message", [
    (["--model", "osl", "--eta1", "0.55", "--eta2", "3", "--density", "1.51", "--mass", "10g"],
     "inadmissible: tension at the wall"),
    (["--model", "osl", "--eta1", "0", "--eta2", "0.5", "--density", "1.51", "--mass", "10g"], "eta1=0 must be > 0"),
    (["--model", "osl", "--eta1", "0.5", "--density", "1.51", "--mass", "10g"], "osl needs eta1 and eta2"),
    (["--model", "janssen", "--K", "0.6", "--density", "1.51", "--mass", "10"], "has no unit"),
    (["--model", "janssen", "--K", "0.6", "--density", "1.51", "--mass", "10furlong"], "unknown mass unit"),
    (["--model", "janssen", "--K", "0.6", "--density", "1.51", "--mass=-10g"], "must be finite and >= 0"),
    (["--model", "janssen", "--K", "0.6", "--density", "-1", "--mass", "10g"], "density_g_cm3=-1 g/cm3 must be > 0"),
    (["--model", "janssen", "--eta1", "1", "--density", "1.51", "--mass", "10g"], "--eta1 does not apply"),
    (["--model", "nope", "--density", "1.51", "--mass", "10g"], "invalid choice"),
    (["--model", "janssen", "--K", "0.6", "--phi-w", "95deg", "--density", "1.51", "--mass", "10g"],
     "phi_w_deg=95 deg is outside"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, message) -> None:
    code, out, err = _run(capsys, "predict", *argv)
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


def test_installed_console_script_runs() -> None:
    proc = subprocess.run([sys.executable, "-m", "daq", "predict", "--model", "janssen", "--K", "0.65",
                           "--density", "1.51", "--mass", "10g"], capture_output=True, text=True, check=False)
    assert proc.returncode == 0 and "M_inf = 61.95 g" in proc.stdout


JSON_LIKE = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=12)
    | st.sampled_from(["M_e", "warning: 3 of 3 values not converged", 'a "quote"', "back\\slash", "tab\t", "\x7f"]),
    lambda inner: st.lists(inner, max_size=4) | st.tuples(inner, inner)
    | st.dictionaries(st.text(max_size=6) | st.integers() | st.none(), inner, max_size=4),
    max_leaves=20)


@settings(derandomize=True, max_examples=400, deadline=None)
@given(value=JSON_LIKE)
def test_the_json_writer_writes_what_json_dumps_writes(value) -> None:
    # the reference: the standard library's json.dumps (NaN and the infinities as it writes them, too)
    assert dumps(value) == json.dumps(value)


def test_a_predicts_json_is_json_dumps_of_its_dict(capsys) -> None:
    code, out, _ = _run(capsys, "predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03", "--density", "1.51",
                        "--mass", "10g", "50g", "500g", "--json")  # 500 g: beyond the validity depth, NaN-free
    assert code == 0 and out == json.dumps(json.loads(out)) + "\n"
