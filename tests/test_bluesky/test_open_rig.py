"""``open_rig``: which rig it opens (a profile, a scene, three URLs) and how it refuses a bad choice."""

from __future__ import annotations

import os

import pytest

from tests.test_bluesky.conftest import requires_extra

requires_extra()  # the whole module is skipped, saying why, without the bluesky extra

from daq.bluesky import open_rig  # noqa: E402
from daq.rig import profile  # noqa: E402


def test_open_rig_without_a_runengine_says_to_create_one_first():
    # no RE fixture: no RunEngine loop is running (every other test's is stopped at its teardown)
    with pytest.raises(ValueError, match="create the RunEngine first"):
        open_rig(sim="paper")


@pytest.mark.parametrize("kwargs, words", [
    (dict(sim="paper", balance="sim://x/balance"), "either sim=SCENE or the device URLs"),
    (dict(balance="sim://x/balance", stepper="sim://x/stepper"), "needs tapper"),
    (dict(rig="nosuchbench"), "no rig profile 'nosuchbench'"),
    (dict(balance="/dev/a", stepper="/dev/b", tapper="/dev/c", seed=3), "only apply to a simulated rig"),
])
def test_a_bad_choice_of_rig_is_one_line_and_opens_nothing(RE, kwargs, words):
    with pytest.raises(ValueError, match=words) as raised:
        open_rig(**kwargs)
    assert "\n" not in str(raised.value)


def test_a_profile_of_sim_urls_opens_that_simulated_rig_under_the_profile_s_name(RE):
    url = "sim://bench9/{}?scene=paper&seed=2"
    rig_file = profile.RigFile({}).with_rig(profile.RigProfile("bench9", *(url.format(d) for d in profile.DEVICES)))
    profile.save(rig_file, profile.rig_file_path(os.environ))
    with open_rig(rig="bench9") as rig:
        assert rig.context.devices.rig_name == "bench9" and rig.context.devices.is_simulated
        assert rig.context.config["sim"]["scene"] == "paper" and rig.context.config["sim"]["seed"] == 2
        assert rig.context.config["rig_profile"]["name"] == "bench9"
        assert rig.context.limits.max_travel_um == 3000.0


def test_three_urls_open_a_rig_as_daq_run_opens_a_real_one(RE):
    import simulator

    sim = simulator.open_rig("bluesky-urls", scene="paper", seed=4)
    try:
        sim_urls = sim.urls
        with open_rig(balance=sim_urls["balance"], stepper=sim_urls["stepper"], tapper=sim_urls["tapper"],
                      home=True, assume_yes=True, max_travel_um=500.0) as rig:
            assert rig.context.devices.rig_name == "bench1" and not rig.context.devices.is_simulated
            assert rig.context.config["urls"] == {k: sim_urls[k] for k in ("balance", "stepper", "tapper")}
            assert rig.stage.travel_range_um()[0] == pytest.approx(rig.stage.home_um - 500.0)
            assert set(rig.context.devices.identities) >= {"balance", "stepper", "tapper"}
    finally:
        simulator.close_rig("bluesky-urls")
