"""Effects: each changes only what it names, an effect that is off draws no random numbers,
and the same scene and seed give the same bytes."""

from __future__ import annotations

import pytest

from simulator.scenes import scene_from_table
from simulator.scenes.effects import EFFECTS

from .harness import connect, new_rig, read_line

DEVICES = ("balance", "stepper", "tapper")

# Each effect switched on strongly enough that a short session must show it.
STRONG = {
    "packing_noise": {},
    "density_scatter": {"loose_sd_g_cm3": 0.01},
    "mobilisation": {},
    "relaxation": {},
    "settling": {},
    "tap_vibration": {},
    "reading_noise": {"sd_g": 0.01},
    "drift": {"rate_g_per_h": 50.0},
    "gauge_noise": {"sd_mm": 0.5},
    "gauge_dropout": {"probability": 1.0},
    "tapper_fault": {"probability": 1.0},
    "stepper_stall": {"probability": 1.0},
    "limit_alarm": {"probability": 1.0},
    "serial_faults": {"devices": ["balance"], "garble_reply_probability": 0.5, "drop_reply_probability": 0.2},
    "boot_delay": {},
    "second_pour": {"after_s": 1.0},
}
# What each effect may change: device replies, or "stage" (where the plate physically is).
CHANGES = {
    "packing_noise": {"balance"},
    "density_scatter": {"balance", "tapper"},  # density -> truth and gauge height
    "mobilisation": {"balance"},
    "relaxation": {"balance"},
    "settling": {"balance"},
    "tap_vibration": {"balance"},
    "reading_noise": {"balance"},
    "drift": {"balance"},
    "gauge_noise": {"tapper"},
    "gauge_dropout": {"tapper"},
    "tapper_fault": {"tapper", "balance"},  # fewer taps: lower density, another truth
    "stepper_stall": {"stage"},  # GRBL never knows; without mobilisation the load does not care
    "limit_alarm": {"stepper", "stage"},
    "serial_faults": {"balance"},
    "boot_delay": {"stepper", "tapper"},
    "second_pour": {"balance", "tapper"},  # more grains: another load and a taller column
}
# The random streams each effect may draw from.
STREAMS = {name: {name} for name in EFFECTS}
STREAMS.update({"mobilisation": set(), "relaxation": set(), "settling": set(), "boot_delay": set(),
                "second_pour": set(), "serial_faults": {"serial_faults.balance"}})


def scene_with(**effects: dict):
    return scene_from_table({"name": "+".join(effects) or "ideal", "effects": effects})


def session(scene, seed: int = 0) -> dict[str, object]:
    """A short scripted session on every device; returns what each device said, and the world."""
    rig = new_rig(scene, seed)
    links = {d: connect(rig, d) for d in DEVICES}
    said: dict[str, list] = {d: [] for d in DEVICES}

    def talk(device: str, command: bytes | None, n: int = 1, timeout_s: float = 8.0) -> None:
        if command is not None:
            links[device].host_write(command)
        for _ in range(n):
            line = read_line(rig, links[device], timeout_s)
            said[device].append(None if line is None else line.decode("latin-1"))

    rig.clock.sleep(0.1)
    for device in ("stepper", "tapper"):  # the banner, if the board is already up
        said[device].append(bytes(links[device].rx).decode("latin-1"))
    rig.clock.sleep(3.0)
    for link in links.values():
        link.rx.clear()
    rig.pour(120.0)
    for _ in range(3):
        talk("balance", b"SI\r\n")
        rig.clock.sleep(0.3)
    talk("balance", b"S\r\n")
    talk("tapper", b"H?\n")
    talk("tapper", b"TAP 5\n")
    talk("tapper", b"H?\n")
    talk("stepper", b"$X\n", 2)
    for _ in range(2):
        talk("stepper", b"$J=G91 Z-0.030 F6\n")
        rig.clock.sleep(1.0)
        talk("stepper", b"?")
        for _ in range(10):
            talk("balance", b"SI\r\n")
            rig.clock.sleep(1.0)
        talk("tapper", b"TAP 3\n")
        talk("tapper", b"N?\n")
    talk("balance", b"S\r\n")
    column = rig.world.column
    return {**said, "stage": round(rig.world.stage_z_mm, 9), "streams": set(rig.streams.used),
            "column": (column.taps, column.truth_g)}


@pytest.fixture(scope="module")
def ideal() -> dict[str, object]:
    return session(scene_with())


def test_every_effect_is_covered_here() -> None:
    assert set(STRONG) == set(CHANGES) == set(STREAMS) == set(EFFECTS)


def test_the_ideal_world_draws_no_random_numbers(ideal) -> None:
    assert ideal["streams"] == set()


def test_the_ideal_world_is_deterministic(ideal) -> None:
    assert session(scene_with()) == ideal


@pytest.mark.parametrize("name", sorted(EFFECTS))
def test_an_effect_draws_only_from_its_own_stream(name: str) -> None:
    out = session(scene_with(**{name: STRONG[name]}))
    assert out["streams"] <= STREAMS[name]


@pytest.mark.parametrize("name", sorted(EFFECTS))
def test_an_effect_changes_only_what_it_names(name: str, ideal) -> None:
    out = session(scene_with(**{name: STRONG[name]}))
    changed = {key for key in (*DEVICES, "stage") if out[key] != ideal[key]}
    assert changed, f"{name} changed nothing"
    assert changed <= CHANGES[name]


def test_switching_on_a_second_effect_leaves_the_first_ones_numbers_alone() -> None:
    alone = session(scene_with(packing_noise={}), seed=3)
    both = session(scene_with(packing_noise={}, reading_noise={"sd_g": 0.01}), seed=3)
    assert both["column"] == alone["column"]  # same packing deviations
    assert both["balance"] != alone["balance"]  # but noisier readings


@pytest.mark.parametrize("scene", ["paper", "faulty"])
def test_same_scene_and_seed_give_the_same_bytes(scene: str) -> None:
    assert session(scene, seed=7) == session(scene, seed=7)


def test_another_seed_gives_other_bytes() -> None:
    assert session("paper", seed=7)["balance"] != session("paper", seed=8)["balance"]
