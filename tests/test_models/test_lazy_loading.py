"""A one-shot prediction loads only what it uses: the model asked for, no ``dataclasses``, ``ast`` or ``json``.

What a process imports is read from ``sys.modules`` in a new interpreter; how long it takes is
``benchmarks/bench_speed.py``'s business.  The records that replaced the dataclasses on that path
(``models._frozen``) are checked against what ``@dataclass(frozen=True)`` gave, and the string reading of
``models/__init__.pyi`` against ``ast``'s.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

import models
from models import registry
from models._frozen import FrozenRecordError
from models.prediction import Prediction
from models.registry import MODELS, Column, Evaluation, Options, get_model

OSL_ROW_1 = ["predict", "--model", "osl", "--eta1", "0.55", "--eta2", "1.03", "--density", "1.51", "--mass", "10g",
             "50g", "120g", "--json"]
OTHER_MODELS = ("models.elastic", "models.ife", "models.empirical", "models.fitting", "models.osl.solver")
DEAD_WEIGHT = ("dataclasses", "inspect", "ast", "json", "numpy")


def _loaded_by_daq(argv: list[str]) -> set[str]:
    """Every module ``daq ARGV`` loaded in a new interpreter (the probe itself imports nothing beyond ``sys``)."""
    code = ("import io, sys, contextlib\nfrom daq.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()):\n    code = main({argv!r})\n"
            "print(code, ' '.join(sorted(sys.modules)))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[0] == "0"
    return set(out[1:])


def test_an_osl_predict_loads_no_other_model_and_no_dead_weight() -> None:
    loaded = _loaded_by_daq(OSL_ROW_1)
    assert {"models.osl.table_floats", "models.registry"} <= loaded  # it did answer from the table in plain Python
    assert {m for m in loaded for name in OTHER_MODELS + DEAD_WEIGHT
            if m == name or m.startswith(name + ".")} == set(), sorted(loaded)


def test_a_janssen_predict_loads_neither_osl_nor_the_others() -> None:
    loaded = _loaded_by_daq(["predict", "--model", "janssen", "--K", "0.6", "--density", "1.5", "--mass", "10g",
                             "--json"])
    assert "models.janssen" in loaded
    assert not {m for m in loaded if m.startswith(("models.osl.", "models.elastic", "models.ife"))}, sorted(loaded)


def test_a_fresh_processs_first_osl_curve_makes_no_dataclass() -> None:
    # the benchmark's fresh-process evaluation: the table's curve (numpy loaded, as a fit's process has it)
    code = ("import sys, numpy\nfrom models.osl import tabulated\nfrom models.osl.solver import osl_curve\n"
            "c = tabulated.osl_curve(numpy.linspace(0.0, 4.0, 200), eta1=0.55, eta2=1.03, mu_w=0.4040262258351568)\n"
            "print(c.solver, 'dataclasses' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["table", "False"]


def test_the_table_lists_every_model_and_makes_each_spec_once() -> None:
    names = ("janssen", "osl", "ife", "ife_moc", "empirical", "elastic", "elastic_coulomb")
    assert tuple(MODELS) == names and len(MODELS) == 7 and "osl" in MODELS and "nope" not in MODELS
    for name in names:
        spec = MODELS[name]
        assert spec.name == name and spec is MODELS[name] is get_model(name) and dict(MODELS.items())[name] is spec
    assert MODELS["elastic"].version == "elastic/1" and MODELS["ife_moc"].version == "ife-moc/1"
    with pytest.raises(KeyError):
        MODELS["nope"]
    with pytest.raises(ValueError, match="unknown model 'nope'; known models: elastic, elastic_coulomb, empirical"):
        get_model("nope")


def test_the_stub_is_read_when_a_public_name_is_first_asked_for() -> None:
    code = ("import models.osl.tabulated, models\nprint(models._where == {})\n"
            "print(callable(models.predict), len(models._where) == len(models.__all__) > 40,\n"
            "      'predict' in dir(models))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["True", "True", "True", "True"]


def test_the_stub_is_read_as_ast_reads_it(tmp_path: Path) -> None:
    stub = Path(models.__file__).with_name("__init__.pyi")
    by_ast = {alias.name: f"models.{node.module}" for node in ast.parse(stub.read_text(encoding="utf-8")).body
              if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module for alias in node.names}
    assert models._declared(stub) == by_ast and len(by_ast) > 40
    odd = tmp_path / "odd.pyi"  # several names, parentheses over lines, a comment, a dotted module
    odd.write_text('"""Doc."""\n\nfrom .a import (\n    x as x,  # why\n    y as y,\n)\n'
                   "from .b.c import z as z, w as w\n", encoding="utf-8")
    assert models._declared(odd) == {"x": "models.a", "y": "models.a", "z": "models.b.c", "w": "models.b.c"}
    odd.write_text("from .a import x as y\n", encoding="utf-8")
    with pytest.raises(ImportError, match="write 'from .a import x as x'"):
        models._declared(odd)


# --- the records: what @dataclass(frozen=True) gave them ---------------------------------------

@dataclasses.dataclass(frozen=True)
class _ColumnAsDataclass:  # the reference: Column as it was declared before
    density_g_cm3: float
    diameter_cm: float
    phi_w_deg: float
    dimension: int = 3


def test_a_column_compares_hashes_and_shows_as_the_dataclass_did() -> None:
    a, b = Column(1.51, 3.8, 22.0), Column(1.51, 3.8, 22.0, 3)
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != Column(1.51, 3.8, 25.0) and a != (1.51, 3.8, 22.0, 3)
    assert repr(a) == repr(_ColumnAsDataclass(1.51, 3.8, 22.0)).replace("_ColumnAsDataclass", "Column")
    assert hash(a) == hash(_ColumnAsDataclass(1.51, 3.8, 22.0))  # both hash the fields' tuple
    assert a.mu_w == math.tan(math.radians(22.0)) == models.wall_friction(22.0)
    with pytest.raises(FrozenRecordError):
        a.phi_w_deg = 25.0  # type: ignore[misc]
    with pytest.raises(AttributeError):  # as dataclasses.FrozenInstanceError is
        del a.density_g_cm3


@pytest.mark.parametrize(("kwargs", "message"), [
    (dict(density_g_cm3=0.0), "density_g_cm3=0 g/cm3 must be > 0"),
    (dict(diameter_cm=-1.0), "diameter_cm=-1 cm must be > 0"),
    (dict(phi_w_deg=90.0), r"phi_w_deg=90 deg is outside \(0, 90\) deg"),
    (dict(dimension=4), "dimension=4 must be 2 or 3"),
])
def test_a_bad_column_is_one_clear_line_also_when_replaced(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Column(**{"density_g_cm3": 1.51, "diameter_cm": 3.8, "phi_w_deg": 22.0, **kwargs})
    with pytest.raises(ValueError, match=message):  # replace runs the checks again, as dataclasses.replace did
        Column(1.51, 3.8, 22.0).replace(**kwargs)


def test_options_keep_their_defaults_as_class_attributes_and_replace_by_name() -> None:
    assert Options.resolution == models.osl.DEFAULT_RESOLUTION and Options.tolerance == models.osl.DEFAULT_TOLERANCE
    o = Options(axis_length_cm=0.2)
    assert (o.resolution, o.diagnostics, o.estimates, o.top, o.bottom) == (64, True, True, "free", "frictionless")
    r = o.replace(resolution=128, estimates=False)
    assert (r.axis_length_cm, r.resolution, r.estimates) == (0.2, 128, False) and o.resolution == 64
    assert r == Options(0.2, 128, estimates=False) and r != o
    assert repr(Options()) == ("Options(axis_length_cm=0.0, resolution=64, tolerance=0.0001, diagnostics=True, "
                               "estimates=True, top='free', bottom='frictionless')")
    with pytest.raises(TypeError, match="no field"):
        o.replace(resolutoin=128)


def test_an_evaluation_compares_by_identity_and_gets_its_own_derived() -> None:
    a, b = Evaluation((1.0,), (True,), 50.0), Evaluation((1.0,), (True,), 50.0)
    assert a != b and a == a and hash(a) != hash(b)  # it holds arrays: never compared by value
    assert a.derived == {} and a.derived is not b.derived and a.valid_up_to_mass_total_g == math.inf
    c = a.replace(m_inf_g=60.0)
    assert (c.mass_apparent_g, c.m_inf_g, a.m_inf_g) == ((1.0,), 60.0, 50.0)


def test_a_predictions_repr_leaves_the_points_out() -> None:
    p = models.predict("janssen", {"m_inf_g": 50.0}, mass_total_g=[10.0], density_g_cm3=1.5, diameter_cm=3.8,
                       phi_w_deg=22.0)
    assert isinstance(p, Prediction) and repr(p).startswith("Prediction(model='janssen', version='janssen/")
    assert "points" not in repr(p) and "axis_length_cm=0.0)" in repr(p)
    assert p == p.replace() and p.replace(model="x").model == "x"
    with pytest.raises(AttributeError):
        p.model = "x"  # type: ignore[misc]


def test_records_survive_pickle_and_deepcopy() -> None:
    # a process pool (the coverage benchmark's) pickles them; neither may go through the refused __setattr__
    import copy
    import pickle

    prediction = Prediction("m", "v", {}, 1.0, (), (), (), (), 2.0)
    for record in (Column(1.51, 3.8, 22.0), Options(resolution=128), prediction):
        for again in (pickle.loads(pickle.dumps(record)), copy.deepcopy(record)):
            assert again == record and again is not record
    assert pickle.loads(pickle.dumps(Column(1.51, 3.8, 25.0))).mu_w == math.tan(math.radians(25.0))


def test_the_registry_module_names_no_model_at_its_top() -> None:
    # the model modules are imported by the functions that make the specs, never at the registry's top
    tree = ast.parse(Path(registry.__file__).read_text(encoding="utf-8"))
    top = {node.module for node in tree.body if isinstance(node, ast.ImportFrom) and node.module}
    top |= {alias.name for node in tree.body if isinstance(node, ast.Import) for alias in node.names}
    assert not {name for name in top if name.startswith("models.") and name != "models.osl"}, sorted(top)
