"""Effect ``second_pour`` and ``Rig.add_grains``: the operator pours again, or adds grains, mid-fill.

Heights are checked against the closed form H = 10 M / (rho pi R^2) mm (R = 1.9 cm, the scenes' tube)
at the scene's loose density, with no density scatter on 'ideal'.
"""

from __future__ import annotations

import math

import pytest

import simulator
from simulator.scenes import scene_from_table

AREA_CM2 = math.pi * 1.9**2


def loose_height_mm(mass_g: float, rho_g_cm3: float = 1.50) -> float:
    return 10.0 * mass_g / (rho_g_cm3 * AREA_CM2)


@pytest.fixture
def rig_with():
    names = []

    def make(**second_pour):
        name = f"second-pour-{len(names)}"
        names.append(name)
        scene = scene_from_table({"name": "second-pour", "effects": {"second_pour": second_pour}})
        return simulator.open_rig(name, scene=scene)
    yield make
    for name in names:
        simulator.close_rig(name)


def test_grains_added_on_top_raise_the_column_by_their_loose_height(rig_with):
    rig = rig_with(after_s=5.0, mass_g=30.0)
    rig.pour(60.0)
    assert rig.world.height_mm() == pytest.approx(loose_height_mm(60.0), rel=1e-12)
    rig.clock.sleep(4.9)
    assert rig.world.height_mm() == pytest.approx(loose_height_mm(60.0), rel=1e-12)  # not yet
    rig.clock.sleep(0.2)
    assert rig.world.height_mm() == pytest.approx(loose_height_mm(90.0), rel=1e-12)
    assert rig.world.column.truth_g > rig.true_apparent_mass_g(60.0, 0.0, 1.50) + 1.0  # more on the plate


def test_pouring_twice_empties_the_tube_first_and_happens_once_per_rig(rig_with):
    rig = rig_with(after_s=5.0, mass_g=30.0, empty_first=True)
    rig.pour(60.0)
    for _ in range(20):
        rig.world.tap()
    assert rig.world.height_mm() < loose_height_mm(60.0)  # compacted
    rig.clock.sleep(5.1)
    assert rig.world.height_mm() == pytest.approx(loose_height_mm(30.0), rel=1e-12)  # 30 g, loose again
    assert rig.world.column.taps == 0
    rig.pour(60.0)  # the next fill: no second pour this time
    rig.clock.sleep(10.0)
    assert rig.world.height_mm() == pytest.approx(loose_height_mm(60.0), rel=1e-12)


def test_adding_grains_beyond_what_the_scene_vouches_for_is_refused_in_one_line():
    rig = simulator.open_rig("second-pour-limit", scene="ideal")
    try:
        rig.pour(150.0)
        with pytest.raises(ValueError, match=r"mass_g=40.0 g is outside \[0, 30\] g"):
            rig.add_grains(40.0)
        rig.add_grains(30.0)
        assert rig.world.height_mm() == pytest.approx(loose_height_mm(180.0), rel=1e-12)
    finally:
        simulator.close_rig("second-pour-limit")
