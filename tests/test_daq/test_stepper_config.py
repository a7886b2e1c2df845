"""The GRBL settings the stepper driver depends on: each honoured, or refused at connect in one line.

Scripted ``$$`` listings for the rules, then the simulated controller (``report_inches``, as
GRBL's ``$13=1``) over sim://: the driver must refuse it before anything moves.
"""

from __future__ import annotations

import pytest

from daq.errors import DeviceError, SafetyLimitError
from daq.instruments.stepper.config import read_config
from daq.instruments.stepper.driver import GrblStepper
from daq.instruments.transport import LineChannel
from tests.helpers.scripted_port import ManualClock, ScriptedPort

# the simulated stage's listing (and the one the real firmware is configured with in the tests)
STAGE = {10: "1", 13: "0", 20: "1", 22: "1", 100: "250.000", 102: "3200.000", 110: "500.000", 112: "60.000",
         120: "10.000", 122: "5.000", 130: "200.000", 132: "20.000"}


def test_the_simulated_stage_listing_is_honoured_with_its_own_numbers():
    config = read_config(STAGE, feed_mm_min=6.0)
    assert (config.steps_per_mm, config.accel_mm_s2, config.max_travel_mm) == (3200.0, 5.0, 20.0)
    assert config.soft_limits and config.reports_mpos
    assert config.step_um == pytest.approx(0.3125)  # 1000 / 3200
    assert config.speed_mm_min == 6.0


@pytest.mark.parametrize(("number", "value", "says"), [
    (13, "1", r"inches \(0\.0001 in = 2\.54 um\).*set \$13=0"),
    (102, "100.000", r"at least 200 .*within 5 um"),
    (102, "0.000", r"at least 200"),
    (112, "0.500", r"at least 1 mm/min"),
    (122, "0.000", r"above 0 mm/s\^2"),
    (132, "0.000", r"Z travel must be above 0 mm with soft limits on"),
    (122, "abc", r"not a number"),
])
def test_a_setting_the_driver_cannot_honour_is_refused_in_one_line_naming_it(number, value, says):
    with pytest.raises(DeviceError, match=says) as info:
        read_config({**STAGE, number: value}, feed_mm_min=6.0)
    text = str(info.value)
    assert f"${number}={value}" in text and "\n" not in text


def test_honoured_settings_change_what_the_driver_uses():
    # $112 below the feed: GRBL runs the jog at $112, and so must the driver's timing
    assert read_config({**STAGE, 112: "3.000"}, feed_mm_min=6.0).speed_mm_min == 3.0
    assert not read_config({**STAGE, 10: "2"}, feed_mm_min=6.0).reports_mpos  # WPos, with Bf
    # no soft limits: a travel of 0 does not matter
    assert not read_config({**STAGE, 20: "0", 132: "0.000"}, feed_mm_min=6.0).soft_limits


def _idle(z, decimals=3):
    return f"<Idle|MPos:{0:.{decimals}f},{0:.{decimals}f},{z:.{decimals}f}|FS:0,0>\r\n".encode()


def _connect_script(listing: dict[int, str], report: bytes):
    settings = b"".join(f"${n}={v}\r\n".encode() for n, v in listing.items()) + b"ok\r\n"
    return [(b"$I\n", b"[VER:1.1h.20190830:]\r\nok\r\n"), (b"$$\n", settings), (b"?", report)]


def test_connect_refuses_a_controller_reporting_inches_without_listing_13():
    listing = {n: v for n, v in STAGE.items() if n != 13}
    port = ScriptedPort(_connect_script(listing, _idle(-0.0012, 4)))
    stage = GrblStepper(LineChannel(port, device="stepper", eol=b"\n"), clock=ManualClock())
    with pytest.raises(DeviceError, match=r"reports positions in inches \(4 decimals\)"):
        stage.connect()
    port.assert_done()  # nothing moved: no jog was sent


def test_a_move_beyond_the_soft_limits_is_refused_before_it_is_sent():
    port = ScriptedPort(_connect_script(STAGE, _idle(-19.990)) + [(b"?", _idle(-19.990))] * 2)
    stage = GrblStepper(LineChannel(port, device="stepper", eol=b"\n"), clock=ManualClock())
    stage.connect()
    with pytest.raises(SafetyLimitError, match=r"-20000 to 0 um \(soft limits \$20=1, \$132=20 mm\)"):
        stage.move_by_um(-30)  # -20.020 mm: GRBL would answer error:15
    port.assert_done()


def test_the_simulated_controller_in_inches_is_refused_at_connect(tmp_path):
    simulator = pytest.importorskip("simulator")
    from daq.rig.bench import open_sim_bench

    scene = tmp_path / "inches.toml"
    scene.write_text('name = "inches"\nextends = "ideal"\n[stepper]\nreport_inches = true\n')
    rig = simulator.open_rig("stepper-config-inches", scene=str(scene))
    try:
        start_mm = rig.world.stage_z_mm
        with pytest.raises(DeviceError, match=r"\$13=1.*refused: reports positions in inches"):
            open_sim_bench(rig)
        assert rig.world.stage_z_mm == start_mm  # refused before homing: the stage never moved
    finally:
        simulator.close_rig("stepper-config-inches")
