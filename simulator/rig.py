"""A simulated rig — one world, one clock, a balance, a stepper and a tapper — and the registry.

Rigs are created by name with :func:`open_rig` or by opening a ``sim://RIG/...`` port; every
port of one rig shares its world. What is not on the wire (the operator's pour, the true
apparent mass for checking fits) is on the :class:`Rig` object.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

from .devices.balance import BalanceDevice
from .devices.base import Device, RigContext
from .devices.grbl.controller import StepperDevice
from .devices.tapper import TapperDevice
from .scenes import Scene, SceneError, parse_scene
from .scenes.spec import require_range
from .wire.link import Link
from .wire.urls import DEVICES, build_sim_url
from .world import World
from .world.clock import SimClock
from .world.streams import RandomStreams
from .world.truth import DENSITY_STEP_G_CM3, TruthModel

_RIGS: dict[str, Rig] = {}
_REGISTRY = threading.RLock()
_CHECKED: set[Scene] = set()  # scenes whose masses were already checked against the truth model


class RigMismatch(ValueError):
    """A rig of that name exists with a different scene, seed or clock."""


class RigClock:
    """The clock a procedure uses with a simulated rig: ``monotonic()`` and ``sleep(seconds)``."""

    def __init__(self, clock: SimClock, lock: threading.RLock) -> None:
        self._clock = clock
        self._lock = lock
        self.realtime = clock.realtime

    def monotonic(self) -> float:
        """Simulated seconds since the rig was created."""
        with self._lock:
            return self._clock.monotonic()

    def sleep(self, seconds: float) -> None:
        """Let ``seconds`` of simulated time pass (the devices and the world run meanwhile).

        On a realtime rig the wall-clock wait happens outside the rig lock, so that other
        threads can use the rig's ports meanwhile; the due events then run in order.
        """
        if not self._clock.realtime:
            with self._lock:
                self._clock.sleep(seconds)
            return
        with self._lock:
            target = self._clock.monotonic() + _checked_seconds(seconds)
        self._clock.wait_until(target)
        with self._lock:
            self._clock.advance_to(target)


def _checked_seconds(seconds: float) -> float:
    s = float(seconds)
    if not (math.isfinite(s) and s >= 0.0):
        raise ValueError(f"seconds={seconds!r} s must be finite and >= 0 s")
    return s


def load_scene(scene: str | Path | Scene) -> Scene:
    """Return a scene (built-in name, TOML path or Scene), checked against the truth model.

    Raises
    ------
    SceneError
        Invalid scene, or masses/overloads beyond the range the truth model vouches for.
    """
    parsed = parse_scene(scene)
    if parsed not in _CHECKED:
        check_truth_range(parsed, TruthModel(parsed))
        _CHECKED.add(parsed)
    return parsed


def check_truth_range(scene: Scene, truth: TruthModel) -> None:
    """Refuse a scene whose pours can reach depths the truth model cannot vouch for."""
    c = scene.compaction
    scatter = scene.effect("density_scatter")
    low = c.loose_density_g_cm3 - (4.0 * scatter.loose_sd_g_cm3 if scatter else 0.0)
    n = max(2, math.ceil((c.max_density_g_cm3 - low) / DENSITY_STEP_G_CM3) + 1)
    densities = [low + i * (c.max_density_g_cm3 - low) / (n - 1) for i in range(n)]
    try:
        truth.check_range(densities)
    except SceneError as exc:
        raise SceneError(f"scene {scene.name!r}: {exc}") from None


class Rig:
    """One simulated rig (create it with :func:`open_rig`, not directly).

    Attributes
    ----------
    scene : Scene
        The parsed, frozen scene.
    clock : RigClock
        ``monotonic()`` / ``sleep(seconds)`` in simulated time.
    world : World
        The column, the stage and the plate load (for tests and the pour API).
    """

    def __init__(self, name: str, scene: Scene, seed: int, *, realtime: bool, source: str) -> None:
        self.name = name
        self.scene = scene
        self.seed = seed
        self.realtime = realtime
        self.scene_source = source
        self.lock = threading.RLock()
        self.sim_clock = SimClock(realtime=realtime)
        self.clock = RigClock(self.sim_clock, self.lock)
        self.streams = RandomStreams(seed)
        self.truth = TruthModel(scene)
        self.world = World(scene, self.sim_clock, self.streams, self.truth)
        ctx = RigContext(self.sim_clock, self.world, self.streams, scene)
        self.devices: dict[str, Device] = {
            "balance": BalanceDevice(ctx), "stepper": StepperDevice(ctx), "tapper": TapperDevice(ctx)}
        faults = scene.effect("serial_faults")
        self.links = {
            name: Link(dev, self.sim_clock, self.streams, faults if faults and name in faults.devices else None)
            for name, dev in self.devices.items()}
        self.closed = False

    @property
    def urls(self) -> dict[str, str]:
        """sim:// URL of each device: keys "balance", "stepper", "tapper"."""
        return {d: build_sim_url(self.name, d, self.scene_source, self.seed, self.realtime) for d in DEVICES}

    def pour(self, mass_total_g: float, overload_g: float = 0.0) -> None:
        """Empty the tube, pour a fresh loose packing of M_t (g) and put the piston Q (g) on top.

        The plate and the stepper are left where they are. Raises ValueError naming the value,
        the allowed range and the unit.
        """
        m, q = self._checked_load(mass_total_g, overload_g)
        with self.lock:
            self.sim_clock.catch_up()
            self.world.pour(m, q)

    def add_grains(self, mass_g: float) -> None:
        """Pour ``mass_g`` (g) of loose grains on top of the column in the tube (grains added mid-run).

        Raises ValueError naming the value, the allowed range and the unit (the tube's total
        stays within the scene's ``rig.mass_total_max_g``).
        """
        with self.lock:
            c = self.world.column
            already = 0.0 if c is None else c.mass_total_g + c.added_g
            limit = max(self.scene.rig.mass_total_max_g - already, 0.0)
            m = require_range("mass_g", mass_g, 0.0, limit, "g")
            self.sim_clock.catch_up()
            self.world.add_grains(m)

    def truth_at(self, density_g_cm3: float) -> dict:
        """Return the truth model at a density: model, params, m_inf_g (and how it is evaluated)."""
        rho = require_range("density_g_cm3", density_g_cm3, 0.1, self.scene.rig.grain_density_g_cm3, "g/cm3")
        return self.truth.describe(rho)

    def true_apparent_mass_g(self, mass_total_g: float, overload_g: float, density_g_cm3: float) -> float:
        """Return the noise-free M_e (g) the truth model gives for M_t, Q (g) at a density (g/cm3)."""
        m, q = self._checked_load(mass_total_g, overload_g)
        rho = require_range("density_g_cm3", density_g_cm3, 0.1, self.scene.rig.grain_density_g_cm3, "g/cm3")
        return self.truth.apparent_mass_g(m, q, rho)

    def _checked_load(self, mass_total_g: float, overload_g: float) -> tuple[float, float]:
        """Validate (M_t, Q) against the scene's limits, which the truth model vouches for."""
        rig = self.scene.rig
        q = require_range("overload_g", overload_g, 0.0, rig.overload_max_g, "g")
        if q > 0.0:
            limit = min(rig.overload_mass_total_max_g, rig.mass_total_max_g)
            why = f"under an overload of {q:g} g (scene {self.scene.name!r}, rig.overload_mass_total_max_g)"
        else:
            limit, why = rig.mass_total_max_g, f"(scene {self.scene.name!r}, rig.mass_total_max_g)"
        try:
            m = require_range("mass_total_g", mass_total_g, 0.0, limit, "g")
        except ValueError as exc:
            raise ValueError(f"{exc} {why}: the truth model vouches for no more") from None
        return m, q

    def attach(self, device: str, port: object, *, baudrate: int, dtr: bool) -> Link:
        """Connect a host port to ``device``; raises OSError-like RuntimeError if it is in use."""
        with self.lock:
            if self.closed:
                raise RigClosed(f"rig {self.name!r} is closed")
            link = self.links[device]
            if link.port is not None and link.port is not port:
                raise PortBusy(f"sim://{self.name}/{device} is already open (one port per device, as on real hardware)")
            self.sim_clock.catch_up()
            link.attach(port, baudrate, dtr=dtr)
            return link

    def close(self) -> None:
        """Take every line down; open ports raise on their next read or write."""
        with self.lock:
            self.closed = True
            for link in self.links.values():
                link.kill(f"rig {self.name!r} was closed")

    def matches(self, scene: str | Path | Scene | None, seed: int | None, realtime: bool | None) -> str | None:
        """Return why (scene, seed, realtime) differ from this rig's, or None if they agree."""
        wanted = []
        if scene is not None and not self._same_scene(scene):
            wanted.append(f"scene {_scene_label(scene)!r}")
        if seed is not None and seed != self.seed:
            wanted.append(f"seed {seed}")
        if realtime is not None and realtime != self.realtime:
            wanted.append("realtime" if realtime else "simulated time")
        if not wanted:
            return None
        clock = "realtime" if self.realtime else "simulated time"
        return (f"rig {self.name!r} is already running scene {self.scene.name!r} (from {self.scene_source!r}) "
                f"with seed {self.seed} on {clock}; asked for {', '.join(wanted)}. "
                "Close it first or use another rig name.")

    def _same_scene(self, scene: str | Path | Scene) -> bool:
        if isinstance(scene, Scene):
            return scene == self.scene
        if str(scene) in (self.scene_source, self.scene.name):
            return True
        return parse_scene(scene) == self.scene


class PortBusy(RuntimeError):
    """The device's port is already open."""


class RigClosed(RuntimeError):
    """The rig was closed."""


def _scene_label(scene: str | Path | Scene) -> str:
    return scene.name if isinstance(scene, Scene) else str(scene)


def open_rig(name: str, *, scene: str | Path | Scene = "ideal", seed: int = 0, realtime: bool = False) -> Rig:
    """Create the rig ``name``, or return it if it exists with the same scene, seed and clock.

    Raises
    ------
    RigMismatch
        The rig exists with another scene, seed or clock (the message names both).
    SceneError
        The scene is invalid or asks for masses the truth model cannot vouch for.
    ValueError
        Bad name or seed.
    """
    return _open(name, scene, seed, realtime)


def _open(name: str, scene: str | Path | Scene | None, seed: int | None, realtime: bool | None) -> Rig:
    if not isinstance(name, str) or not name or any(c in name for c in "/?#"):
        raise ValueError(f"rig name {name!r} must be a non-empty string without '/', '?' or '#'")
    with _REGISTRY:
        rig = _RIGS.get(name)
        if rig is not None and not rig.closed:
            problem = rig.matches(scene, seed, realtime)
            if problem:
                raise RigMismatch(problem)
            return rig
        source = scene if scene is not None else "ideal"
        parsed = load_scene(source)
        label = parsed.name if isinstance(source, Scene) else str(source)
        rig = Rig(name, parsed, 0 if seed is None else seed, realtime=bool(realtime), source=label)
        _RIGS[name] = rig
        return rig


def join_rig(name: str, scene: str | None, seed: int | None, realtime: bool | None) -> Rig:
    """Open or join a rig from sim:// URL parts (values left out match any existing rig)."""
    return _open(name, scene, seed, realtime)


def get_rig(name: str) -> Rig:
    """Return the open rig ``name``; KeyError (listing the open rigs) if there is none."""
    with _REGISTRY:
        rig = _RIGS.get(name)
        if rig is None or rig.closed:
            raise KeyError(f"no simulated rig {name!r}; open rigs: {', '.join(sorted(_RIGS)) or 'none'}")
        return rig


def close_rig(name: str) -> None:
    """Close the rig ``name`` (its ports go dead) and forget it; nothing happens if there is none."""
    with _REGISTRY:
        rig = _RIGS.pop(name, None)
    if rig is not None:
        rig.close()


def open_rigs() -> list[str]:
    """Names of the rigs that are open."""
    with _REGISTRY:
        return sorted(_RIGS)
