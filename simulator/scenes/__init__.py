"""Scenes: the rig, the truth model and the effects of one simulated world, from TOML.

A scene is a small TOML file (or a built-in name: ``ideal``, ``paper``, ``faulty``, ``elastic``, ...)::

    name = "my-rig"
    extends = "paper"              # optional: start from another scene (built-in name or path)

    [rig]
    mass_total_max_g = 150.0

    [effects]
    drift = false                  # switch an inherited effect off

    [effects.reading_noise]        # switch an effect on (with defaults for missing keys)
    sd_g = 0.005

Every section and effect is validated when the scene is loaded: unknown keys and effects are
rejected with the list of valid ones, values outside their range with the range and unit, and
masses the truth model cannot vouch for are refused (see :mod:`simulator.world.truth`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from .effects import EFFECTS
from .spec import SceneError, build, describe_range, param, spec_of

BUILTIN_SCENES = ("ideal", "paper", "faulty", "garbled-stepper", "elastic")
# Parameter sets a scene may fix for each truth model (sorted key tuples).
TRUTH_PARAMS = {"osl": (("eta1", "eta2"),), "janssen": (("k",), ("m_inf_g",)), "elastic": (("nu",),)}
# Models with no Table-1 row to take their parameters from: a scene must fix them.
TRUTH_PARAMS_REQUIRED = ("elastic",)


@dataclass(frozen=True)
class ElasticTruthParams:
    """The fixed parameter of an elastic truth (``[truth] model = "elastic"``, ``params = {nu = ...}``)."""

    # The range of the elastic model's shipped table (models/elastic/table.py, NU): inside it the truth
    # is interpolated in milliseconds; outside, every value would be a finite-element solve of seconds.
    nu: float = param(0.45, low=0.10, high=0.46, doc="Poisson ratio of the packing")


# Declared ranges (units, bounds) of a truth model's fixed parameters, checked like any scene value.
TRUTH_PARAM_SPECS: dict[str, type] = {"elastic": ElasticTruthParams}


@dataclass(frozen=True)
class RigSpec:
    """The column and its limits (the seed paper's rig by default)."""

    diameter_cm: float = param(3.8, unit="cm", low=0.5, high=100.0, doc="tube diameter D")
    phi_w_deg: float = param(22.0, unit="deg", low=0.0, high=90.0, open_low=True, open_high=True,
                             doc="wall friction angle")
    grain_density_g_cm3: float = param(2.6, unit="g/cm3", low=0.1, high=25.0, doc="bead material density")
    grain_diameter_mm: float = param(2.0, unit="mm", low=0.01, high=50.0, doc="bead diameter")
    plate_stiffness_n_m: float = param(2.0e4, unit="N/m", low=1.0, high=1e9, doc="balance spring under the plate")
    mass_total_max_g: float = param(180.0, unit="g", low=0.0, high=1e5, open_low=True, doc="largest pour allowed")
    overload_max_g: float = param(100.0, unit="g", low=0.0, high=1e5, doc="largest overload piston allowed")
    overload_mass_total_max_g: float = param(40.0, unit="g", low=0.0, high=1e5,
                                             doc="largest pour allowed under an overload piston")


@dataclass(frozen=True)
class TruthSpec:
    """The model that gives the true apparent mass, and optionally fixed parameters."""

    model: str = param("osl", choices=("osl", "janssen", "elastic"), doc="truth model")
    params: Any = param(None, doc="fixed parameters, e.g. {eta1 = 0.55, eta2 = 1.03} or {nu = 0.45} (elastic); "
                                  "default: Table 1 at the density (osl, janssen)")

    def __post_init__(self) -> None:
        if self.params is None:
            if self.model in TRUTH_PARAMS_REQUIRED:
                needs = ", ".join(f"{f.name} = ... in {describe_range(spec_of(f))}"
                                  for f in dataclasses.fields(TRUTH_PARAM_SPECS[self.model]))
                raise SceneError(f"truth.model={self.model!r} has no default parameters: give params = {{{needs}}}")
            return
        if not isinstance(self.params, (dict, tuple)):
            raise SceneError(f"truth.params={self.params!r} must be a table such as {{eta1 = 0.55, eta2 = 1.03}}")
        items = tuple(sorted(dict(self.params).items()))
        allowed = TRUTH_PARAMS[self.model]
        if tuple(k for k, _ in items) not in allowed:
            options = " or ".join("{" + ", ".join(keys) + "}" for keys in allowed)
            raise SceneError(f"truth.params for model {self.model!r} must be {options}, got {dict(items)!r}")
        for key, value in items:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value != value:
                raise SceneError(f"truth.params.{key}={value!r} must be a number")
        if self.model in TRUTH_PARAM_SPECS:
            build(TRUTH_PARAM_SPECS[self.model], dict(items), "truth.params")  # ranges, with units
        object.__setattr__(self, "params", tuple((k, float(v)) for k, v in items))


@dataclass(frozen=True)
class CompactionSpec:
    """Density after n taps (Knight et al. 1995 logarithmic law).

    ``rho(n) = max - (max - loose) / (1 + rate * ln(1 + n / tap_scale))``.
    """

    loose_density_g_cm3: float = param(1.50, unit="g/cm3", low=0.1, high=25.0, doc="density right after pouring")
    max_density_g_cm3: float = param(1.64, unit="g/cm3", low=0.1, high=25.0, doc="asymptotic density")
    rate: float = param(0.75, low=0.0, high=100.0, doc="B, compaction rate")
    tap_scale: float = param(5.0, unit="taps", low=0.0, high=1e6, open_low=True,
                             doc="tau, taps before compaction slows")


@dataclass(frozen=True)
class BalanceSpec:
    """The MT-SICS balance under the plate (default: a 610 g x 1 mg Excellence XS603S)."""

    model_name: str = param("XS603S Excellence", doc="type, reported by I2")
    serial: str = param("B123456789", doc="serial number, reported by I4 and @")
    capacity_g: float = param(610.0, unit="g", low=0.0, high=1e6, open_low=True, doc="capacity (S + above)")
    readability_g: float = param(0.001, unit="g", choices=(0.1, 0.01, 0.001, 0.0001), doc="display resolution")
    baudrate: int = param(9600, choices=(600, 1200, 2400, 4800, 9600, 19200, 38400), doc="serial speed")
    update_rate_hz: float = param(10.0, unit="Hz", low=0.1, high=100.0, doc="internal reading rate (SIR rate)")
    stability_window_s: float = param(0.5, unit="s", low=0.0, high=60.0, open_low=True, doc="stability detector window")
    stability_band_g: float = param(0.005, unit="g", low=0.0, high=1e3, doc="stable if readings span at most this")
    stability_timeout_s: float = param(5.0, unit="s", low=0.0, high=3600.0, doc="S, Z, T give up with '... I' after")
    latency_s: float = param(0.02, unit="s", low=0.0, high=10.0, doc="command processing time")


@dataclass(frozen=True)
class StepperSpec:
    """The GRBL 1.1h controller and the plate's lead-screw stage (only Z is connected)."""

    baudrate: int = param(115200, choices=(9600, 19200, 38400, 57600, 115200, 230400), doc="serial speed")
    steps_per_mm: float = param(3200.0, unit="steps/mm", low=1.0, high=1e6, doc="$102")
    max_rate_mm_min: float = param(60.0, unit="mm/min", low=0.0, high=1e5, open_low=True, doc="$112")
    acceleration_mm_s2: float = param(5.0, unit="mm/s2", low=0.0, high=1e5, open_low=True, doc="$122")
    max_travel_mm: float = param(20.0, unit="mm", low=0.0, high=1e4, open_low=True, doc="$132")
    homing: bool = param(True, doc="$22: homing cycle enabled (boots locked in Alarm)")
    soft_limits: bool = param(True, doc="$20: soft limits (needs homing)")
    report_inches: bool = param(False, doc="$13: report positions and feeds in inches (4 and 1 decimals)")
    homing_pulloff_mm: float = param(1.0, unit="mm", low=0.0, high=100.0, doc="$27")
    homing_seek_mm_min: float = param(500.0, unit="mm/min", low=0.0, high=1e5, open_low=True, doc="$25")
    homing_feed_mm_min: float = param(25.0, unit="mm/min", low=0.0, high=1e5, open_low=True, doc="$24")
    start_position_mm: float = param(-1.0, unit="mm", low=-1e4, high=0.0, doc="stage below the home switch at power-up")
    latency_s: float = param(0.002, unit="s", low=0.0, high=10.0, doc="line processing time")


@dataclass(frozen=True)
class TapperSpec:
    """The TAPR/1 tapper and height-gauge controller."""

    baudrate: int = param(115200, choices=(9600, 19200, 38400, 57600, 115200), doc="serial speed")
    serial: str = param("TPR-0001", doc="serial number, reported by ID?")
    tap_period_s: float = param(0.5, unit="s", low=0.0, high=60.0, open_low=True, doc="time per tap")
    gauge_min_mm: float = param(5.0, unit="mm", low=0.0, high=1e4, doc="shortest column the gauge reads")
    gauge_max_mm: float = param(300.0, unit="mm", low=0.0, high=1e4, doc="tallest column the gauge reads")
    latency_s: float = param(0.005, unit="s", low=0.0, high=10.0, doc="command processing time")


SECTIONS: dict[str, type] = {
    "rig": RigSpec, "truth": TruthSpec, "compaction": CompactionSpec,
    "balance": BalanceSpec, "stepper": StepperSpec, "tapper": TapperSpec,
}
TOP_KEYS = ("name", "description", "extends", "effects", *SECTIONS)


@dataclass(frozen=True)
class Scene:
    """A parsed, validated scene. ``effects`` holds only the effects that are on."""

    name: str = "custom"
    description: str = ""
    rig: RigSpec = field(default_factory=RigSpec)
    truth: TruthSpec = field(default_factory=TruthSpec)
    compaction: CompactionSpec = field(default_factory=CompactionSpec)
    balance: BalanceSpec = field(default_factory=BalanceSpec)
    stepper: StepperSpec = field(default_factory=StepperSpec)
    tapper: TapperSpec = field(default_factory=TapperSpec)
    effects: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        _check_consistency(self)

    def effect(self, name: str) -> Any:
        """Return the parameters of effect ``name`` if the scene switches it on, else None."""
        if name not in EFFECTS:
            raise KeyError(f"unknown effect {name!r}; valid effects: {', '.join(EFFECTS)}")
        return dict(self.effects).get(name)

    @property
    def effect_names(self) -> tuple[str, ...]:
        """Names of the effects that are on, sorted."""
        return tuple(name for name, _ in self.effects)


def parse_scene(scene: str | Path | Scene) -> Scene:
    """Return a validated Scene from a built-in name, a path to a TOML file, or a Scene.

    Raises
    ------
    SceneError
        Unknown name or unreadable file, or invalid content (the message names the key).
    """
    if isinstance(scene, Scene):
        return scene
    return scene_from_table(_load_table(str(scene), set()), default_name=_default_name(str(scene)))


def scene_from_table(table: dict, *, default_name: str = "custom") -> Scene:
    """Return a Scene from an already-merged table (keys as in a scene file, no ``extends``)."""
    unknown = sorted(set(table) - set(TOP_KEYS))
    if unknown:
        raise SceneError(f"scene: unknown key {unknown[0]!r}; valid keys: {', '.join(TOP_KEYS)}")
    sections: dict[str, Any] = {name: build(cls, table.get(name, {}), name) for name, cls in SECTIONS.items()}
    name = table.get("name", default_name)
    description = table.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise SceneError("scene: name and description must be strings")
    return Scene(name=name, description=description, effects=_build_effects(table.get("effects", {})), **sections)


def _build_effects(table: Any) -> tuple[tuple[str, Any], ...]:
    if not isinstance(table, dict):
        raise SceneError(f"effects must be a table, got {table!r}")
    on: list[tuple[str, Any]] = []
    for name, value in sorted(table.items()):
        if name not in EFFECTS:
            raise SceneError(f"effects: unknown effect {name!r}; valid effects: {', '.join(EFFECTS)}")
        if value is False:
            continue
        params = {} if value is True else value
        on.append((name, build(EFFECTS[name], params, f"effects.{name}")))
    return tuple(on)


def _load_table(source: str, seen: set[str]) -> dict:
    """Read a scene table and merge it over the scene it extends (recursively)."""
    if source in seen:
        raise SceneError(f"scene {source!r} extends itself (cycle: {' -> '.join(sorted(seen))})")
    table = _read_toml(source)
    base_name = table.pop("extends", None)
    if base_name is None:
        return table
    if not isinstance(base_name, str):
        raise SceneError(f"scene {source!r}: extends={base_name!r} must be a scene name or path")
    base = _load_table(_resolve_relative(base_name, source), seen | {source})
    base.pop("name", None)
    base.pop("description", None)
    return _merge(base, table)


def _read_toml(source: str) -> dict:
    if source in BUILTIN_SCENES:
        text = resources.files("simulator.scenes.files").joinpath(f"{source}.toml").read_text(encoding="utf-8")
        where = f"built-in scene {source!r}"
    else:
        path = Path(source)
        if not path.is_file():
            raise SceneError(f"scene {source!r} is neither a built-in ({', '.join(BUILTIN_SCENES)}) nor a TOML file")
        text, where = path.read_text(encoding="utf-8"), str(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{where}: not valid TOML: {exc}") from None


def _resolve_relative(name: str, source: str) -> str:
    """A relative ``extends`` path is taken relative to the file that names it."""
    if name in BUILTIN_SCENES or Path(name).is_absolute() or source in BUILTIN_SCENES:
        return name
    return str(Path(source).parent / name)


def _merge(base: dict, over: dict) -> dict:
    """Deep-merge two TOML tables (``over`` wins); an effect given as a table replaces ``true``."""
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _default_name(source: str) -> str:
    return source if source in BUILTIN_SCENES else Path(source).stem


def _check_consistency(scene: Scene) -> None:
    """Cross-field rules that no single parameter range can express."""
    c, t, s = scene.compaction, scene.tapper, scene.stepper
    if not c.loose_density_g_cm3 < c.max_density_g_cm3:
        raise SceneError(f"compaction: loose_density_g_cm3={c.loose_density_g_cm3:g} must be below "
                         f"max_density_g_cm3={c.max_density_g_cm3:g} g/cm3")
    if c.max_density_g_cm3 >= scene.rig.grain_density_g_cm3:
        raise SceneError(f"compaction: max_density_g_cm3={c.max_density_g_cm3:g} g/cm3 must be below the bead "
                         f"density rig.grain_density_g_cm3={scene.rig.grain_density_g_cm3:g} g/cm3")
    if not t.gauge_min_mm < t.gauge_max_mm:
        raise SceneError(f"tapper: gauge_min_mm={t.gauge_min_mm:g} must be below gauge_max_mm={t.gauge_max_mm:g} mm")
    if s.soft_limits and not s.homing:
        raise SceneError("stepper: soft_limits = true needs homing = true (GRBL error:10 'Homing not enabled')")
    if -s.start_position_mm > s.max_travel_mm:
        raise SceneError(f"stepper: start_position_mm={s.start_position_mm:g} mm is beyond "
                         f"max_travel_mm={s.max_travel_mm:g} mm")


def describe_effects() -> list[tuple[str, str, list[str]]]:
    """Return (effect, summary, ["param = default unit  doc", ...]) for --help style listings."""
    rows = []
    for name, cls in EFFECTS.items():
        summary = (cls.__doc__ or "").strip().splitlines()[0]
        lines = []
        for f in dataclasses.fields(cls):
            spec = f.metadata.get("spec")
            unit = f" {spec.unit}" if spec and spec.unit else ""
            lines.append(f"{f.name} = {f.default!r}{unit}  {spec.doc if spec else ''}".rstrip())
        rows.append((name, summary, lines))
    return rows
