"""The OSL table read and evaluated in plain Python (``models.osl.table_floats``) against the numpy evaluator.

The reference is ``models.osl.tabulated.curve``, the numpy evaluation of the same table (itself checked
against the march in test_osl_table): the float path must give its values, estimates, flags and converged
range to rounding, read the shipped file to the same numbers as ``numpy.load``, and refuse (so that the
caller takes the numpy path) wherever the table does not hold the request.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

import models
from models import registry
from models.osl import lattice_numpy, solver, table, tabulated
from models.osl import table_floats as tf
from models.osl.params import characteristics, m_inf_unit


@pytest.fixture(autouse=True)
def _the_table_answers_curves(monkeypatch):
    """These tests set the table against the march: the table answers every curve it holds, whatever this
    process has loaded (by default the compiled march answers curves once loaded: ``tabulated.CURVES``)."""
    monkeypatch.setattr(tabulated, "CURVES", "always")


TOL = 1e-4  # the default tolerance


def test_the_copied_constants_are_the_solvers():
    # the solver imports numpy, so its constants that decide a request's extent are copied
    assert (tf.X_CAP, tf.NODE_BUDGET, tf.JANSSEN_LIMIT_RATIO, tf.WINDOW_STEPS) == (
        solver.X_CAP, solver._NODE_BUDGET, solver._JANSSEN_LIMIT_RATIO, lattice_numpy._WINDOW_STEPS)


def test_the_file_read_without_numpy_holds_numpys_arrays():
    with np.load(table.TABLE_PATH) as npz:
        for i in range(len(tf.PATCHES)):
            tf.load_patch.cache_clear()
            got = tf.load_patch(i)
            assert got is not None
            coef = npz[f"coef_{i}"]
            assert (got.patch.n_eta1 * got.patch.n_delta, got.columns) == coef.shape
            assert np.array_equal(np.frombuffer(got.coef, dtype=np.float32).reshape(coef.shape), coef)
            bounds = npz[f"bound_f0_{i}"]
            for row, n in enumerate(got.patch.resolutions):
                assert got.bound_f0[n] == bounds[row].tolist()


@pytest.mark.parametrize("array", [np.zeros(()), np.arange(3.0), np.zeros((288, 1744), np.float32), np.zeros((1, 0)),
                                   np.zeros((2, 3, 4)), np.zeros((3, 2), order="F"), np.zeros(1, ">f8"),
                                   np.zeros(4, np.int64), np.zeros(2, [("a", "<f8")])])
def test_an_npy_header_is_read_as_literal_eval_reads_it(array):
    # the reference: numpy's own header of the array (np.save), read by ast.literal_eval
    import ast
    import io

    buf = io.BytesIO()
    np.save(buf, array)
    raw = buf.getvalue()
    start = 10 if raw[6] == 1 else 12  # format 1.0: a 2-byte header length, 2.0 and 3.0: 4 bytes
    size = int.from_bytes(raw[8:start], "little")
    text = raw[start:start + size].decode("latin1")
    assert tf._npy_header(text) == ast.literal_eval(text)
    # and the forms numpy does not write are left to literal_eval too
    assert tf._npy_header("{'shape': (2,), 'fortran_order': False, 'descr': '<f8'}") == {
        "descr": "<f8", "fortran_order": False, "shape": (2,)}


def test_depth_classes_are_the_tables():
    rng = np.random.default_rng(5)
    for n in (64, 128):
        s = np.concatenate([rng.uniform(0, 3.6, 400), np.arange(0, 3.6, 1 / n), [1 - 4 / n, 2 + 4 / n]])
        assert [tf.depth_class(float(v), n, 8) for v in s] == table.depth_class(s, n, 8).tolist()


def _random_requests(count: int, seed: int):
    """Admissible parameter points inside a patch, a resolution it answers, 1-8 masses down to its depth."""
    rnd = random.Random(seed)
    out = []
    while len(out) < count:
        patch = rnd.choice(tf.PATCHES)
        e1 = math.exp(rnd.uniform(*map(math.log, patch.eta1_range)))
        e2 = table.eta2_of(e1, rnd.uniform(*patch.delta_range))
        if tf.MU_W * e2 >= 0.999 or (patch is tf.PATCHES[1] and tf.PATCHES[0].holds(e1, e2)):
            continue
        n = rnd.choice(patch.resolutions)
        scale = characteristics(e1, e2).round_trip_depth / m_inf_unit(e1, e2, tf.MU_W, 3)
        xs = sorted(rnd.uniform(0.0, patch.s_max * 0.999) * scale for _ in range(rnd.randint(1, 8)))
        out.append((xs, e1, e2, n))
    return out


@pytest.mark.slow
def test_values_estimates_flags_and_range_are_the_numpy_evaluators_to_rounding():
    flagged = 0
    for xs, e1, e2, n in _random_requests(40, seed=23):
        got = tf.curve(xs, e1, e2, tf.MU_W, n, TOL)
        ref = tabulated.curve(np.array(xs), e1, e2, tf.MU_W, 3, n, TOL)
        assert got is not None and ref is not None, (e1, e2, n, xs)
        # values: the same arithmetic in another order (the numpy evaluator's Richardson rows, its dot products)
        np.testing.assert_allclose(got.f0, ref.f0, rtol=0, atol=1e-13)
        # estimates: differences of the three marches' values, so rounding is relatively larger there
        np.testing.assert_allclose(got.f0_error, ref.f0_error, rtol=1e-6, atol=1e-15)
        assert got.f0_converged == tuple(bool(v) for v in ref.f0_converged)
        assert got.f0_converged_to_x == pytest.approx(ref.f0_converged_to_x, rel=1e-12)
        assert got.m_inf_unit == ref.m_inf_unit and got.undefined_from_x == ref.singular.undefined_from_x
        flagged += sum(not v for v in got.f0_converged)
    assert flagged > 0  # the sample reaches unconverged values too (next to the front returns)


def test_one_request_matches_the_numpy_evaluator():
    (xs, e1, e2, n), = _random_requests(1, seed=4)
    got, ref = tf.curve(xs, e1, e2, tf.MU_W, n, TOL), tabulated.curve(np.array(xs), e1, e2, tf.MU_W, 3, n, TOL)
    assert got is not None and ref is not None
    np.testing.assert_allclose(got.f0, ref.f0, rtol=0, atol=1e-13)
    assert got.f0_converged == tuple(bool(v) for v in ref.f0_converged)


@pytest.mark.parametrize("why, args", [
    ("another wall friction", dict(mu_w=math.tan(math.radians(25.0)))),
    ("a resolution the table lacks", dict(n=256)),
    ("the second patch at 128", dict(e1=0.5, e2=table.eta2_of(0.5, 0.75), n=128)),
    ("eta1 outside every patch", dict(e1=3.0, e2=0.5)),
    ("deeper than the patch", dict(xs=[0.5, 7.3])),  # row 1: the main patch ends at x 7.07, validity at 7.64
    ("no points", dict(xs=[])),
])
def test_it_refuses_where_the_table_does_not_hold_the_request_and_so_does_numpys(why, args):
    call = dict(xs=[0.2, 1.0], e1=0.55, e2=1.03, mu_w=tf.MU_W, n=128) | args
    assert tf.curve(call["xs"], call["e1"], call["e2"], call["mu_w"], call["n"], TOL) is None, why
    if call["xs"]:
        ref = tabulated.curve(np.array(call["xs"]), call["e1"], call["e2"], call["mu_w"], 3, call["n"], TOL)
        assert ref is None, why


def test_predict_in_a_process_with_numpy_takes_numpys_path_and_says_so():
    # numpy is loaded here (this test imports it): the float path steps aside
    p = models.predict("osl", {"eta1": 0.55, "eta2": 1.03}, mass_total_g=[10.0, 50.0], density_g_cm3=1.51,
                       diameter_cm=3.8, phi_w_deg=22.0)
    assert p.derived["osl_pure_python"] == 0.0 and p.derived["osl_table"] == 1.0


def test_the_float_evaluator_steps_aside_for_what_it_does_not_hold(monkeypatch):
    import sys

    spec = registry.get_model("osl")
    column = registry.Column(1.51, 3.8, 22.0, 3)
    opts = registry.Options(resolution=128)
    params = {"eta1": 0.55, "eta2": 1.03}
    monkeypatch.delitem(sys.modules, "numpy")  # as in a fresh process (restored after the test)
    monkeypatch.setattr(registry, "_osl_float_calls", 0)  # whatever this process asked before
    ev = spec.evaluate_floats(params, column, [10.0, 50.0], [0.0, 0.0], opts)
    assert ev is not None and ev.derived["osl_pure_python"] == 1.0
    assert spec.evaluate_floats(params, column, [10.0, 50.0], [0.0, 20.0], opts) is None  # an overload
    assert spec.evaluate_floats(params, registry.Column(1.51, 3.8, 25.0, 3), [10.0], [0.0], opts) is None
    assert spec.evaluate_floats(params, column, [10.0] * (registry.OSL_FLOAT_POINTS + 1),
                                [0.0] * (registry.OSL_FLOAT_POINTS + 1), opts) is None
    monkeypatch.setattr(registry, "_osl_float_calls", registry.OSL_FLOAT_CALLS)  # a script that keeps asking
    assert spec.evaluate_floats(params, column, [10.0], [0.0], opts) is None
