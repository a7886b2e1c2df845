"""The Python side of a simulated rig: open/get/close, pour, truth, clock."""

from __future__ import annotations

import dataclasses
import math

import pytest

import simulator
from tests.helpers.vectors import load_vector

from .harness import new_rig


def test_open_rig_returns_the_same_rig_for_the_same_scene_and_seed() -> None:
    rig = simulator.open_rig("api-same", scene="paper", seed=3)
    assert simulator.open_rig("api-same", scene="paper", seed=3) is rig
    assert simulator.get_rig("api-same") is rig
    simulator.close_rig("api-same")
    with pytest.raises(KeyError, match="no simulated rig 'api-same'"):
        simulator.get_rig("api-same")
    simulator.close_rig("api-same")  # closing twice is harmless


def test_urls_name_each_device_of_the_rig() -> None:
    rig = new_rig("paper", seed=4)
    assert set(rig.urls) == {"balance", "stepper", "tapper"}
    for device, url in rig.urls.items():
        parts = simulator.parse_sim_url(url)
        assert (parts.rig, parts.device, parts.scene, parts.seed) == (rig.name, device, "paper", 4)


@pytest.mark.parametrize("kwargs, words", [
    ({"mass_total_g": -1.0}, ["mass_total_g=-1.0", "[0, 180]", "g"]),
    ({"mass_total_g": 500.0}, ["mass_total_g=500.0", "[0, 180]"]),
    ({"mass_total_g": 50.0, "overload_g": 250.0}, ["overload_g=250.0", "[0, 100]"]),
    ({"mass_total_g": 50.0, "overload_g": 20.0}, ["mass_total_g=50.0", "[0, 40]", "overload_mass_total_max_g"]),
    ({"mass_total_g": "lots"}, ["mass_total_g='lots'", "not a number"]),
    ({"mass_total_g": math.nan}, ["mass_total_g=nan"]),
])
def test_pour_rejects_bad_values_naming_value_range_and_unit(kwargs: dict, words: list[str]) -> None:
    rig = new_rig("ideal")
    with pytest.raises(ValueError) as info:
        rig.pour(**kwargs)
    for word in words:
        assert word in str(info.value)


def test_truth_at_gives_model_parameters_and_m_inf() -> None:
    rig = new_rig("ideal")
    truth = rig.truth_at(1.51)
    assert truth["model"] == "osl"
    assert truth["params"] == {"eta1": 0.55, "eta2": 1.03}  # Table 1, row 1
    # closed form M_inf^OSL at 1.51 g/cm3, D = 3.8 cm, phi_w = 22 deg
    assert truth["m_inf_g"] == pytest.approx(load_vector("osl_table1_closed_forms")["m_inf_g"][0], abs=0.05)


def test_janssen_truth_is_the_closed_form(tmp_path) -> None:
    scene = tmp_path / "janssen.toml"
    scene.write_text('[truth]\nmodel = "janssen"\nparams = {k = 0.65}\n[rig]\noverload_mass_total_max_g = 180.0\n')
    rig = new_rig(str(scene))
    mu = math.tan(math.radians(22.0))
    m_inf = 1.51 * math.pi * 3.8**3 / (16 * 0.65 * mu)  # Janssen, 3D
    assert m_inf == pytest.approx(61.9, abs=0.05)  # Table 1
    for m_t, q in [(10.0, 0.0), (100.0, 0.0), (150.0, 60.0)]:
        x = m_t / m_inf
        expected = m_inf * (1 - math.exp(-x)) + q * math.exp(-x)
        assert rig.true_apparent_mass_g(m_t, q, 1.51) == pytest.approx(expected, rel=1e-12)


ELASTIC_IDEAL = '[truth]\nmodel = "elastic"\nparams = {nu = 0.45}\n'  # the ideal rig (no effects), elastic truth


@pytest.mark.parametrize("m_t, q, taps", [(120.0, 0.0, 5), (11.0, 0.0, 0), (30.0, 50.0, 20)])
def test_elastic_truth_balance_reads_the_elastic_model(tmp_path, m_t: float, q: float, taps: int) -> None:
    from models import predict

    from .harness import connect, exchange

    scene = tmp_path / "elastic-ideal.toml"
    scene.write_text(ELASTIC_IDEAL)
    rig = new_rig(str(scene))
    balance, tapper = connect(rig, "balance"), connect(rig, "tapper")
    rig.pour(m_t, q)
    if taps:
        exchange(rig, tapper, f"TAP {taps}\n".encode(), 2)  # banner, OK TAP n
    # the density from the compaction law with the default [compaction] (Knight et al. 1995), by hand
    rho = 1.64 - (1.64 - 1.50) / (1.0 + 0.75 * math.log1p(taps / 5.0))
    expected = predict("elastic", {"nu": 0.45}, mass_total_g=[m_t], overload_g=q, density_g_cm3=rho,
                       diameter_cm=3.8, phi_w_deg=22.0).mass_apparent_g[0]
    assert 0.0 < expected < m_t + q
    word, stable, value, unit = exchange(rig, balance, b"S\r\n")[0].split()
    assert (word, stable, unit) == ("S", "S", "g")
    assert float(value) == pytest.approx(expected, abs=0.0005 + 1e-4)  # 1 mg display, interpolation < 1e-4 g
    assert rig.truth_at(rho)["params"] == {"nu": 0.45}


# What each truth loads: an elastic world never imports OSL's compiled march, an OSL world never the finite elements.
LOADED = ("import sys, simulator; r = simulator.open_rig('a', scene={scene!r}); r.pour(60.0); "
          "r.true_apparent_mass_g(60.0, 0.0, 1.55); print(*(m for m in {modules!r} if m in sys.modules))")


@pytest.mark.parametrize("scene, absent", [
    ("elastic", ("numba", "models.osl.solver")),
    ("ideal", ("skfem", "models.elastic.fem", "models.elastic.model")),
])
def test_a_world_loads_only_its_truth_model(scene: str, absent: tuple[str, ...]) -> None:
    import subprocess
    import sys

    code = LOADED.format(scene=scene, modules=absent + ("simulator.world.truth",))
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["simulator.world.truth"]  # the probe sees modules; none of the others


def test_ideal_balance_reads_the_truth_after_pouring_and_tapping() -> None:
    from .harness import connect, exchange

    rig = new_rig("ideal")
    balance, tapper = connect(rig, "balance"), connect(rig, "tapper")
    rig.pour(120.0, 0.0)
    exchange(rig, tapper, b"TAP 5\n", 2)  # banner, OK TAP 5
    rho = rig.world.density_g_cm3()
    expected = rig.true_apparent_mass_g(120.0, 0.0, rho)
    line = exchange(rig, balance, b"S\r\n")[0]
    assert line == f"S S {expected:10.3f} g"


def test_scene_is_frozen() -> None:
    rig = new_rig("paper")
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.scene.name = "other"


def test_clock_sleep_rejects_negative_durations() -> None:
    rig = new_rig("ideal")
    with pytest.raises(ValueError, match="seconds=-1"):
        rig.clock.sleep(-1)
    t0 = rig.clock.monotonic()
    rig.clock.sleep(3600.0)  # an hour of simulated time, instantly
    assert rig.clock.monotonic() - t0 == 3600.0


def test_bad_rig_names_are_rejected() -> None:
    for name in ("", "a/b", "x?y"):
        with pytest.raises(ValueError, match="rig name"):
            simulator.open_rig(name)


def test_three_urls_name_one_rig_or_are_refused_saying_why():
    from simulator import SimUrlError, parse_rig_urls

    same = {d: f"sim://bench/{d}?scene=paper&seed=3" for d in ("balance", "stepper", "tapper")}
    rig = parse_rig_urls(same)
    assert (rig.rig, rig.scene, rig.seed) == ("bench", "paper", 3)
    with pytest.raises(SimUrlError, match="must name one rig, scene and seed"):
        parse_rig_urls({**same, "tapper": "sim://bench/tapper?scene=paper&seed=4"})
    with pytest.raises(SimUrlError, match="unknown device"):
        parse_rig_urls({**same, "tapper": "sim://bench/tap"})
