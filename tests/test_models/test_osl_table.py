"""The precomputed OSL table (models.osl.table) against the march it stands for, and the fits' fast path.

The march (``solver.osl_curve``, which never reads the table) is the independent reference here: the
table's numbers (``tabulated.osl_curve``) are compared with it at parameter points drawn off the table's
build nodes, never with the table's own numbers.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from models.fitting import fit_model
from models.osl import solver, table, tabulated
from models.osl.params import characteristics, m_inf_unit
from models.prediction import predict
from models.registry import Column, Options, get_model

MU_W = table.MU_W
RIG = dict(density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=22.0)


@pytest.fixture(autouse=True)
def _the_table_answers_curves(monkeypatch):
    """These tests set the table against the march: the table answers every curve it holds, whatever this
    process has loaded (by default the compiled march answers curves once loaded: ``tabulated.CURVES``)."""
    monkeypatch.setattr(tabulated, "CURVES", "always")


def _points(patch: table.Patch, count: int, seed: int) -> list[tuple[float, float]]:
    """Admissible random (eta1, eta2) inside the patch (answered by it), none a build node."""
    rng = np.random.default_rng(seed)
    earlier = table.PATCHES[:table.PATCHES.index(patch)]
    out: list[tuple[float, float]] = []
    while len(out) < count:
        eta1 = math.exp(rng.uniform(*np.log(patch.eta1_range)))
        eta2 = table.eta2_of(eta1, rng.uniform(*patch.delta_range))
        if MU_W * eta2 < 0.999 and not any(p.holds(eta1, eta2) for p in earlier):
            out.append((eta1, eta2))
    return out


def _curves(x, **kwargs):
    ours = tabulated.osl_curve(x, mu_w=MU_W, **kwargs)
    assert ours is not None
    return ours, solver.osl_curve(x, mu_w=MU_W, **kwargs)


def test_the_table_is_shipped_and_read():
    # a table built for another layout is ignored (the fast path would silently vanish): this one is read
    assert table.load() is not None
    assert table.TABLE_PATH.stat().st_size < 3e6


def test_the_mapped_table_holds_numpy_loads_arrays(tmp_path):
    # the table is read from the mapped file (no zipfile): numpy's own npz reader is the reference
    tab = table.load()
    assert tab is not None
    with np.load(table.TABLE_PATH) as npz:
        for i, p in enumerate(tab.patches):
            assert p.coef.raw.dtype == npz[f"coef_{i}"].dtype
            assert np.array_equal(p.coef.raw, npz[f"coef_{i}"])
            for row, n in enumerate(p.patch.resolutions):
                assert np.array_equal(p.bound_f0[n], npz[f"bound_f0_{i}"][row])
                assert np.array_equal(p.bound_fq[n], npz[f"bound_fq_{i}"][row])
        # a compressed npz (not readable as views of the file) and another layout are refused, not misread
        arrays = {k: npz[k] for k in npz.files}
    packed = tmp_path / "packed.npz"
    np.savez_compressed(packed, **arrays)
    from models.osl import table_floats

    assert table_floats.read_arrays(["coef_0"], str(packed)) is None
    other = tmp_path / "other.npz"
    np.savez(other, **{**arrays, "layout": arrays["layout"] + 1.0})
    assert table_floats.read_arrays(["coef_0"], str(other)) is None
    plain = tmp_path / "plain.npz"
    np.savez(plain, **arrays)
    got = table_floats.read_arrays(["coef_1"], str(plain))
    assert got is not None and np.array_equal(np.asarray(got["coef_1"][0]).reshape(got["coef_1"][1]), arrays["coef_1"])


@pytest.mark.parametrize("patch_index", range(len(table.PATCHES)))
@pytest.mark.parametrize("resolution", [64, 128])
def test_table_values_are_the_march_within_the_bound_off_the_build_grid(patch_index, resolution):
    patch = table.PATCHES[patch_index]
    if resolution not in patch.resolutions:
        pytest.skip("this patch holds the default resolution only")
    rng = np.random.default_rng(100 + patch_index)
    flags = same_f0 = same_fq = 0
    for eta1, eta2 in _points(patch, 6, seed=7 + patch_index + resolution):
        ch = characteristics(eta1, eta2)
        s = np.sort(rng.uniform(0.0, patch.s_max, 60))
        x = s * ch.round_trip_depth / m_inf_unit(eta1, eta2, MU_W, 3)
        ours, march = _curves(x, eta1=eta1, eta2=eta2, resolution=resolution)
        assert ours.solver == "table" and march.solver == "lattice"
        tab = table.find(eta1, eta2, MU_W, 3, resolution, float(s.max()))
        assert tab is not None
        b0, bq = tab.bounds(s, resolution)
        assert (np.abs(ours.f0 - march.f0) <= b0).all()
        bounded = x < march.singular.field_unbounded_from_x
        assert (np.abs(ours.fq - march.fq)[bounded] <= bq[bounded]).all()
        # the estimates are the march's (from the table's traces) plus the bound: never below the march's by much
        relevant = march.f0_error > 1e-6
        assert (ours.f0_error[relevant] >= 0.25 * march.f0_error[relevant]).all()
        flags += x.size
        same_f0 += int((ours.f0_converged == march.f0_converged).sum())
        same_fq += int((ours.fq_converged == march.fq_converged).sum())
        assert ours.f0_converged_to_x == pytest.approx(march.f0_converged_to_x, abs=0.02)
    # f0's flags differ only where the march's estimate sits at the tolerance; fQ's also just past the third
    # front return, where the table's bound on fQ (1e-4) takes it over the tolerance (the march is rarely
    # converged there either)
    assert same_f0 >= 0.98 * flags and same_fq >= 0.95 * flags


def test_the_table_matches_the_paper_rows_reference_within_its_tolerance():
    # the independent reference (tests/data/reference/osl_3d_table1.toml, row 1), through the table
    x = np.array([0.1, 0.25, 0.5, 0.75, 1.0, 1.5])
    f0 = np.array([0.0969, 0.2306, 0.4229, 0.5778, 0.6966, 0.8330])
    fq = np.array([0.9377, 0.8452, 0.6938, 0.5464, 0.4047, 0.1491])
    c = tabulated.osl_curve(x, eta1=0.55, eta2=1.03, mu_w=MU_W)
    assert c is not None and c.solver == "table"
    assert np.abs(c.f0 - f0).max() < 1e-4 and np.abs(c.fq - fq).max() < 1.5e-4


def test_the_tables_derivatives_are_the_marchs_differences():
    # d f0 / d eta and d fQ / d eta at fixed x, against central differences of the march (not of the table)
    eta1, eta2 = 0.61, 0.83
    x = np.array([0.2, 0.7, 1.3, 2.4, 3.1])
    got = tabulated.values_and_gradient(x, eta1, eta2, MU_W, 3, 64)
    assert got is not None
    _, _, df0, dfq = got
    for j, step in enumerate((1e-4, 1e-4)):
        plus, minus = [eta1, eta2], [eta1, eta2]
        plus[j] += step
        minus[j] -= step
        from models.osl.solver import _lattice_curve

        a = _lattice_curve(x, *plus, MU_W, 3, 64, 1e-4, (), False, False)
        b = _lattice_curve(x, *minus, MU_W, 3, 64, 1e-4, (), False, False)
        assert np.allclose(df0[j], (a.f0 - b.f0) / (2 * step), atol=2e-5)
        assert np.allclose(dfq[j], (a.fq - b.fq) / (2 * step), atol=2e-4)


@pytest.mark.parametrize(("kwargs", "why"), [
    (dict(eta1=3.0, eta2=0.5), "eta1 outside the table"),
    (dict(eta1=0.3, eta2=1.6), "delta = 0.83, outside every patch"),
    (dict(eta1=0.55, eta2=1.03, resolution=256), "a resolution the table does not hold"),
    (dict(eta1=0.55, eta2=1.03, dimension=2), "a 2D column"),
    (dict(eta1=0.55, eta2=1.03, axis_length_r=0.05), "an axis regularisation length"),
])
def test_outside_the_table_the_march_answers(kwargs, why):
    # through the model's evaluator, which asks the table first: OslCurve.solver says which answered
    spec, rig = get_model("osl"), dict(RIG)
    column = Column(rig["density_g_cm3"], rig["diameter_cm"], rig["phi_w_deg"], kwargs.pop("dimension", 3))
    options = Options(resolution=kwargs.pop("resolution", 64), axis_length_cm=1.9 * kwargs.pop("axis_length_r", 0.0))
    ev = spec.evaluate(kwargs, column, np.array([20.0, 60.0]), np.zeros(2), options)
    assert ev.derived["osl_table"] == 0.0, why
    inside = spec.evaluate({"eta1": 0.55, "eta2": 1.03}, Column(1.51, 3.8, 22.0), np.array([20.0, 60.0]),
                           np.zeros(2), Options())
    assert inside.derived["osl_table"] == 1.0
    assert tabulated.osl_curve([0.5, 1.5], eta1=0.55, eta2=1.03, mu_w=MU_W) is not None


def test_another_wall_friction_or_a_deep_point_is_not_in_the_table():
    assert tabulated.osl_curve([0.5], eta1=0.55, eta2=1.03, mu_w=math.tan(math.radians(25.0))) is None
    # row 1: 3.5 round trips are x = 7.1; M_e is undefined from x = 7.64: x = 7.3 is past the table, not past validity
    assert tabulated.osl_curve([0.5, 7.3], eta1=0.55, eta2=1.03, mu_w=MU_W) is None
    assert tabulated.osl_curve([0.5, 6.9], eta1=0.55, eta2=1.03, mu_w=MU_W) is not None
    assert table.refusal(0.55, 1.03, MU_W, 3, 64, 3.6) is not None
    assert table.refusal(0.55, 1.03, MU_W, 3, 64, 3.4) is None


def test_an_overloads_tension_check_is_the_marchs():
    x = [0.1, 0.9, 1.9]
    ours, march = _curves(x, eta1=0.55, eta2=1.03, overloads_over_m_inf=[0.4, (2.0, 1.0)])
    assert ours.solver == "table" and ours.tension == march.tension and len(ours.tension) == 2


def _ensemble(e1: float, e2: float, fills: int = 1, seed: int = 3):
    m_t = np.linspace(5.0, 190.0, 12)
    truth = np.asarray(predict("osl", {"eta1": e1, "eta2": e2}, mass_total_g=m_t, **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    return m_t, truth + np.random.default_rng(seed).normal(0.0, 1.0, 12) * delta / math.sqrt(fills), delta


@pytest.mark.parametrize(("e1", "e2", "fills"), [(0.55, 1.03, 1), (0.55, 1.03, 30), (0.87, 0.49, 1)])
def test_a_fit_on_the_fast_path_finds_the_marchs_minimum(e1, e2, fills, monkeypatch):
    m_t, m_e, delta = _ensemble(e1, e2, fills)
    sigma = delta / math.sqrt(fills) if fills > 1 else None
    fast = fit_model("osl", m_t, m_e, delta, sigma_g=sigma, **RIG)
    monkeypatch.setattr(table, "ENABLED", False)
    slow = fit_model("osl", m_t, m_e, delta, sigma_g=sigma, **RIG)
    assert fast.derived["osl_table"] == 1.0 and slow.derived["osl_table"] == 0.0
    assert fast.success and slow.success
    for name in ("eta1", "eta2"):
        assert abs(fast.params[name] - slow.params[name]) < 0.01 * slow.stderr[name], name
        assert fast.stderr[name] == pytest.approx(slow.stderr[name], rel=1e-3), name
    assert fast.e == pytest.approx(slow.e, rel=1e-6)
    assert fast.converged == slow.converged


def test_a_fit_with_overloads_on_the_fast_path_finds_the_marchs_minimum(monkeypatch):
    # half the points under a 20 g overload: the residuals use fQ, the Jacobian its derivatives
    m_t = np.linspace(5.0, 120.0, 12)
    q = np.where(np.arange(12) % 2 == 1, 20.0, 0.0)
    truth = np.asarray(predict("osl", {"eta1": 0.6, "eta2": 0.8}, mass_total_g=m_t, overload_g=q,
                               **RIG).mass_apparent_g)
    delta = 0.05 + 0.04 * truth
    m_e = truth + np.random.default_rng(11).normal(0.0, 1.0, 12) * delta
    fast = fit_model("osl", m_t, m_e, delta, overload_g=q, **RIG)
    monkeypatch.setattr(table, "ENABLED", False)
    slow = fit_model("osl", m_t, m_e, delta, overload_g=q, **RIG)
    assert fast.derived["osl_table"] == 1.0 and slow.derived["osl_table"] == 0.0
    for name in ("eta1", "eta2"):
        assert abs(fast.params[name] - slow.params[name]) < 0.01 * slow.stderr[name], name
    assert fast.warnings == slow.warnings  # the tension check's verdicts too


def test_a_fit_the_table_does_not_hold_is_todays_fit():
    m_t, m_e, delta = _ensemble(0.55, 1.03)
    r = fit_model("osl", m_t, m_e, delta, density_g_cm3=1.51, diameter_cm=3.8, phi_w_deg=25.0)
    assert r.success and r.derived["osl_table"] == 0.0


@pytest.mark.slow
def test_a_fresh_process_evaluates_and_fits_osl_without_numba():
    code = (
        "import sys, numpy as np\n"
        "from models.prediction import predict\n"
        "from models.fitting import fit_model\n"
        "c = predict('osl', {'eta1': 0.55, 'eta2': 1.03}, mass_total_g=np.linspace(1, 200, 200), density_g_cm3=1.51,"
        " diameter_cm=3.8, phi_w_deg=22.0)\n"
        "m = np.linspace(5, 190, 12)\n"
        "r = fit_model('osl', m, 53 * (1 - np.exp(-m / 53)), 0.05 + 0.04 * m / 4, density_g_cm3=1.51,"
        " diameter_cm=3.8, phi_w_deg=22.0)\n"
        "print(c.derived['osl_table'], r.derived['osl_table'], 'numba' in sys.modules,"
        " 'models.osl.lattice' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["1.0", "1.0", "False", "False"]


def test_the_builds_check_reproduces_the_shipped_bounds_on_a_sample():
    # the build's own check (models.osl.build_table.compare) on two fresh points: every difference it finds
    # is within the bound the shipped table carries (four times the largest the build saw)
    from models.osl import build_table

    tab = table.load()
    assert tab is not None
    for i, patch in enumerate(table.PATCHES):
        got = build_table.compare(patch, _points(patch, 2, seed=500 + i), seed=500 + i, n=64, depths=40)
        assert (got["f0"] <= tab.patches[i].bound_f0[64]).all() and (got["fq"] <= tab.patches[i].bound_fq[64]).all()
        assert got["values"] == 80 and got["flags"] <= 2


def test_by_default_a_process_answers_as_its_first_evaluation_decided(monkeypatch):
    # a fresh process (numpy, no numba): the table, and still the table after it loads the compiled march (a
    # process never changes its answers halfway); this one, with the march loaded before its first
    # evaluation: the march, within the error estimates of the table's answer
    evaluate = ("get_model('osl').evaluate({'eta1': 0.55, 'eta2': 1.03}, Column(1.51, 3.8, 22.0, 3),"
                " np.array([10.0, 50.0, 120.0]), np.zeros(3), Options())")
    code = ("import sys\nimport numpy as np\nfrom models.registry import Column, Options, get_model\n"
            f"ev = {evaluate}\nnumba = 'numba' in sys.modules\nimport models.osl.lattice\nlater = {evaluate}\n"
            "print(ev.derived['osl_table'], numba, later.derived['osl_table'], *ev.mass_apparent_g, *ev.error_g)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[:3] == ["1.0", "False", "1.0"]
    fresh, fresh_err = np.array(out[3:6], dtype=float), np.array(out[6:9], dtype=float)
    from models.osl import lattice  # noqa: F401 - loaded, as in a long-lived process

    monkeypatch.setattr(tabulated, "CURVES", "auto")
    monkeypatch.setattr(tabulated, "_auto_answer", None)  # as in a process whose first evaluation is this one
    here = get_model("osl").evaluate({"eta1": 0.55, "eta2": 1.03}, Column(1.51, 3.8, 22.0, 3),
                                     np.array([10.0, 50.0, 120.0]), np.zeros(3), Options())  # the same call
    assert here.derived["osl_table"] == 0.0
    assert np.all(np.abs(here.mass_apparent_g - fresh) <= np.maximum(fresh_err, here.error_g))
    assert not np.array_equal(here.mass_apparent_g, fresh)  # two answers, not one path twice


@pytest.mark.parametrize("diagnostics", [True, False])
def test_the_curves_estimates_are_the_march_functions_on_the_tables_traces(diagnostics):
    # the table's curve makes its estimates in one pass of its own; the reference is lattice_numpy's
    # windowed_estimates and scan_depths (the march's functions) run on the table's whole traces
    from models.osl import lattice_numpy

    rng = np.random.default_rng(41)
    for patch in table.PATCHES:
        for eta1, eta2 in _points(patch, 3, seed=17):
            for n in patch.resolutions:
                ch = characteristics(eta1, eta2)
                m_inf = m_inf_unit(eta1, eta2, MU_W, 3)
                x = np.sort(rng.uniform(0.0, patch.s_max * 0.99, 150)) * ch.round_trip_depth / m_inf
                c = tabulated.osl_curve(x, eta1=eta1, eta2=eta2, mu_w=MU_W, resolution=n, diagnostics=diagnostics)
                assert c is not None and c.solver == "table"
                tab = table.find(eta1, eta2, MU_W, 3, n, float(x.max()) * m_inf / ch.round_trip_depth)
                tr = tab.traces(eta1, eta2, n)
                traces = lattice_numpy.wall_traces(((ch.round_trip_depth / (n // 2), tr.coarsest),
                                                    (ch.round_trip_depth / n, tr.coarse),
                                                    (ch.round_trip_depth / (2 * n), tr.fine)), n, 2.0)
                z = x * m_inf
                e0, eq = lattice_numpy.windowed_estimates(traces, m_inf, z)
                b0, bq = tab.bounds(z / ch.round_trip_depth, n)
                # rounding: the traces' nodes to 1e-16, their differences (the estimates) to some 1e-13
                assert np.allclose(c.f0_error, e0 + b0, rtol=1e-9, atol=1e-12)
                assert np.allclose(c.fq_error, eq + bq, rtol=1e-9, atol=1e-12)
                if diagnostics:
                    z_scan = lattice_numpy.scan_depths(traces, float(z.max()))
                    s0, sq = lattice_numpy.windowed_estimates(traces, m_inf, z_scan)
                    b0, bq = tab.bounds(z_scan / ch.round_trip_depth, n)
                    # (the points lie above the validity depth, so the scan's first failure is the range)
                    assert c.f0_converged_to_x == pytest.approx(
                        lattice_numpy.first_bad(z_scan, s0 + b0, c.tolerance) / m_inf, abs=1e-12)
                    assert c.fq_converged_to_x == pytest.approx(min(
                        lattice_numpy.first_bad(z_scan, sq + bq, c.tolerance) / m_inf,
                        c.singular.field_unbounded_from_x), abs=1e-12)
