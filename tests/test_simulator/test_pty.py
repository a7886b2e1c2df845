"""``python -m simulator``: the rig on pseudo-terminals, opened with pyserial like real ports."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
import serial

from tests.helpers.orphans import dies_with_parent

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not hasattr(os, "openpty"), reason="pseudo-terminals are POSIX only")]


def spawn():
    proc = subprocess.Popen(dies_with_parent([sys.executable, "-m", "simulator", "--scene", "ideal", "--seed", "1"]),
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    names = [proc.stdout.readline().split() for _ in range(4)]
    return proc, names, json.loads(proc.stdout.readline())


def stop(proc) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    for stream in (proc.stdout, proc.stderr, proc.stdin):
        stream.close()


@pytest.fixture(scope="module")
def server():
    proc, names, info = spawn()
    try:
        yield proc, names, info
    finally:
        stop(proc)


def test_prints_one_line_per_device_and_a_json_line(server) -> None:
    _, names, info = server
    assert [n[0] for n in names] == ["balance", "stepper", "tapper", "control"]
    assert {n[0]: n[1] for n in names} == {k: info[k] for k in ("balance", "stepper", "tapper", "control")}
    assert info["scene"] == "ideal" and info["seed"] == 1
    assert all(os.path.exists(info[k]) for k in ("balance", "stepper", "tapper", "control"))


def test_devices_answer_on_real_serial_ports_and_the_operator_pours(server) -> None:
    proc, _, info = server
    with serial.Serial(info["tapper"], 115200, timeout=5) as tapper:
        assert tapper.readline() == b"TAPR/1 ready\r\n"  # opening the port resets the board
        tapper.write(b"N?\n")
        assert tapper.readline() == b"N 0\r\n"
    with serial.Serial(info["stepper"], 115200, timeout=5) as stepper:
        assert stepper.read_until(b"unlock]\r\n").endswith(b"Grbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n")
    proc.stdin.write("pour 0g 50g\n")
    proc.stdin.flush()
    assert proc.stdout.readline().strip() == "ok poured 0 g, overload 50 g"
    with serial.Serial(info["balance"], 9600, timeout=5) as balance:
        balance.write(b"S\r\n")
        assert balance.readline() == b"S S     50.000 g\r\n"


def test_the_control_terminal_takes_the_same_commands(server) -> None:
    _, _, info = server
    with serial.Serial(info["control"], timeout=5) as control:
        control.write(b"pour 12kg\n")
        assert control.readline().startswith(b"error: mass_total_g=12000.0 g is outside [0, 180] g")
        control.write(b"pour 120\n")
        assert control.readline() == b"error: mass='120' is not a mass with a unit; write e.g. 120g or 0.12kg\n"
        control.write(b"pour 0g 20g\n")
        assert control.readline() == b"ok poured 0 g, overload 20 g\n"
        control.write(b"status\n")
        status = json.loads(control.readline())
        assert status["plate_load_g"] == 20.0 and status["overload_g"] == 20.0 and status["stage_z_mm"] == -1.0


def test_sigterm_stops_it_cleanly() -> None:
    proc, _, _ = spawn()
    try:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=20) == 0
        assert "stopped" in proc.stderr.read()
    finally:
        stop(proc)


def test_a_bad_scene_is_one_line_and_exit_code_2() -> None:
    done = subprocess.run([sys.executable, "-m", "simulator", "--scene", "nosuch"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "nosuch" in done.stderr and "Traceback" not in done.stderr


def test_list_effects_names_every_effect_and_parameter(capsys) -> None:
    from simulator.__main__ import main
    from simulator.scenes.effects import EFFECTS

    assert main(["--list-effects"]) == 0
    out = capsys.readouterr().out
    for name, cls in EFFECTS.items():
        assert f"{name}: " in out
        for field in cls.__dataclass_fields__:
            assert f"    {field} = " in out


def test_show_scene_and_bad_seed(capsys) -> None:
    from simulator.__main__ import main

    assert main(["--scene", "faulty", "--show-scene"]) == 0
    assert "serial_faults" in capsys.readouterr().out
    assert main(["--seed", "-3"]) == 2
    assert "--seed=-3 must be >= 0" in capsys.readouterr().err


def test_a_device_exception_is_logged_and_the_device_reboots_while_the_server_keeps_serving(capsys) -> None:
    import io
    import time

    import simulator
    from simulator.wire.pty_server import PtyServer

    rig = simulator.open_rig("pty-fault-injection", scene="ideal", realtime=True)
    server = PtyServer(rig, out=io.StringIO())
    stepper = rig.devices["stepper"]

    def pump_until(port, token: bytes) -> bytes:
        got, deadline = b"", time.monotonic() + 20.0
        while token not in got and time.monotonic() < deadline:
            server._step()
            got += port.read(4096)
        return got

    try:
        with serial.Serial(server.paths()["stepper"], 115200, timeout=0) as port:
            assert b"Grbl 1.1h" in pump_until(port, b"unlock]\r\n")

            def broken(raw: bytes) -> None:
                raise RuntimeError("injected fault")

            # fault injection: every known crash is fixed, so a bug has to be planted to test the guard
            stepper._execute = broken
            port.write(b"$I\n")
            assert b"Grbl 1.1h ['$' for help]" in pump_until(port, b"unlock]\r\n")  # it rebooted
            del stepper._execute
            port.write(b"$I\n")
            assert b"[VER:1.1h" in pump_until(port, b"ok\r\n")
        assert server.errors == 1
        err = capsys.readouterr().err
        assert "simulator: internal error in stepper: RuntimeError: injected fault" in err
        assert "Traceback" not in err
    finally:
        server.close()
        simulator.close_rig(rig.name)


def test_a_control_terminal_nobody_holds_is_not_selected_on_but_its_last_input_is_read():
    # With no client, a pty master reports a hang-up that select counts as readable at once: left in
    # the read set, it spun the idle server at a full core (and starved the real-firmware tests).
    import os

    from simulator.wire.pty_server import _has_input_or_client, _open_pty

    control = _open_pty("control")
    try:
        assert not _has_input_or_client(control.master)  # nobody has it open
        client = os.open(control.path, os.O_RDWR | os.O_NOCTTY)
        assert _has_input_or_client(control.master)  # a client holds it: select waits for its input
        os.write(client, b"pour 60g\n")
        os.close(client)  # ... and went away before the server read its line
        assert _has_input_or_client(control.master)
        assert os.read(control.master, 100) == b"pour 60g\n"
        assert not _has_input_or_client(control.master)
    finally:
        os.close(control.master)
