"""Simulated rig (balance, stepper, tapper) speaking the real wire protocols.

``import simulator`` registers the ``sim://`` pyserial URL handler, so that drivers open a
simulated device exactly as a real one::

    import serial, simulator
    port = serial.serial_for_url("sim://bench1/balance?scene=paper&seed=7", baudrate=9600, timeout=1)

Ports opened with the same rig name share one simulated world. What is not on the wire is
on the :class:`Rig` (``simulator.open_rig(...)``): the operator's pour, the simulated clock,
the true apparent mass. ``python -m simulator --scene paper`` serves the same devices on
pseudo-terminals. See docs/guide/simulator.md.
"""

import serial as _serial

from .rig import Rig, RigClock, RigMismatch, close_rig, get_rig, load_scene, open_rig, open_rigs
from .scenes import BUILTIN_SCENES, Scene
from .scenes.effects import EFFECTS
from .scenes.spec import SceneError
from .wire.urls import DEVICES, SimUrlError, parse_rig_urls, parse_sim_url

if "simulator.wire" not in _serial.protocol_handler_packages:
    _serial.protocol_handler_packages.append("simulator.wire")

SCENES = BUILTIN_SCENES

__all__ = [
    "BUILTIN_SCENES", "DEVICES", "EFFECTS", "SCENES", "Rig", "RigClock", "RigMismatch", "Scene", "SceneError",
    "SimUrlError", "close_rig", "get_rig", "load_scene", "open_rig", "open_rigs", "parse_rig_urls",
    "parse_sim_url",
]
