"""Swapped ports: a balance port answered by the GRBL stage says so and names the port.

Over the simulator's real serial transport: the balance driver is given the simulated
stepper's ``sim://`` URL, as ``--balance`` given the GRBL's port would.  The GRBL answers an
MT-SICS command with ``error:9`` or ``ok`` (docs/protocols/grbl.md) at its own 115200 baud,
and with bytes >= 0x80 (a UART's reading of a wrong baud rate) at the balance's 9600.
"""

from __future__ import annotations

import uuid

import pytest

import simulator
from daq.errors import DeviceTimeout, WrongDevice
from daq.instruments.balance.driver import MtSicsBalance
from daq.instruments.balance.protocol import looks_like_grbl


@pytest.fixture
def stepper_url():
    rig = f"swap-{uuid.uuid4().hex[:8]}"
    yield f"sim://{rig}/stepper?scene=ideal"
    simulator.close_rig(rig)


@pytest.mark.slow  # the first simulated rig of a process builds its scene (seconds)
def test_a_grbl_on_the_balance_port_is_named_with_the_port(stepper_url):
    balance = MtSicsBalance.open(stepper_url, baudrate=115200)  # the GRBL's own baud rate: it answers
    try:
        with pytest.raises(WrongDevice) as caught:
            balance.identify()
    finally:
        balance.close()
    message = str(caught.value)
    assert stepper_url in message and "GRBL" in message and "swapped" in message
    assert "error:" in message or "ok" in message or "Grbl" in message  # what it answered, shown raw


@pytest.mark.slow  # the first simulated rig of a process builds its scene (seconds)
def test_a_grbl_heard_at_the_balance_baud_rate_names_the_port_and_the_baud_rate(stepper_url):
    balance = MtSicsBalance.open(stepper_url, reply_timeout_s=0.2)  # 9600 baud, as daq opens a balance
    try:
        with pytest.raises(DeviceTimeout) as caught:
            balance.identify()
    finally:
        balance.close()
    message = str(caught.value)
    assert stepper_url in message and "baud rate" in message and "swapped" in message


@pytest.mark.parametrize(("line", "grbl"), [
    (b"ok", True), (b"error:9", True), (b"ALARM:1", True), (b"Grbl 1.1h ['$' for help]", True),
    (b"<Idle|MPos:0.000,0.000,-1.250|FS:0,0>", True), (b"[MSG:Caution: Unlocked]", True),
    (b"S S      12.345 g", False), (b'I2 A "XS204 Excellence 220.0090 g"', False), (b"ES", False), (b"", False),
])
def test_grbl_lines_are_told_from_mt_sics_replies(line, grbl):
    assert looks_like_grbl(line) is grbl
