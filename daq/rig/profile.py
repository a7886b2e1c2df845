"""Rig profiles: one TOML file that names each bench's three device ports and its constants.

A profile is what ``daq run`` would otherwise need as flags on every call: the balance, stepper
and tapper URLs (serial devices, pyserial URLs, or ``sim://`` ports), the tube diameter and the
wall friction angle.  One of the profiles is the default, so that ``daq run --taps 5 --lower 30um
--mass 120g`` runs as typed on a configured bench.  The file (``rigs.toml``) looks like::

    default = "bench1"

    [rigs.bench1]
    balance = "/dev/ttyUSB0"
    stepper = "/dev/ttyACM0"
    tapper = "/dev/ttyACM1"
    diameter_cm = 3.8
    phi_w_deg = 22.0

It lives at ``$SILOLAB_RIG_FILE`` if set, else ``$XDG_CONFIG_HOME/silolab/rigs.toml`` (XDG's
default ``~/.config``).  It is read with :mod:`tomllib` and written by :func:`dumps`, a writer for
exactly this shape (a top-level string and tables of strings and numbers), replaced atomically.
Limits are the fill plan's own (``FillPlan``), so a profile holds nothing a run would refuse.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from daq.errors import PlanError

NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
DEVICES = ("balance", "stepper", "tapper")


class ProfileError(ValueError):
    """A rig file or profile that cannot be used; the message names the file, the key and the value."""


@dataclass(frozen=True)
class RigProfile:
    """One bench: its name, the three device URLs, tube diameter (cm) and wall friction angle (deg)."""

    name: str
    balance: str
    stepper: str
    tapper: str
    diameter_cm: float = 3.8
    phi_w_deg: float | None = None

    def __post_init__(self) -> None:
        if not NAME.match(self.name):
            raise ProfileError(f"rig name {self.name!r}: use 1-64 letters, digits, '_', '-' or '.', "
                               f"starting with a letter or digit")
        for device in DEVICES:
            url = getattr(self, device)
            if not isinstance(url, str) or not url.strip():
                raise ProfileError(f"rig {self.name!r}: {device}={url!r} is not a port or URL")
        # the fill plan's own limits, so that a profile never holds what a run would refuse
        from daq.procedure.plan import FillMetadata, FillPlan

        try:
            FillPlan(mass_total_g=1.0, diameter_cm=self.diameter_cm, metadata=FillMetadata(phi_w_deg=self.phi_w_deg))
        except (PlanError, TypeError) as exc:
            raise ProfileError(f"rig {self.name!r}: {exc}") from None

    def settings(self) -> dict[str, Any]:
        """The profile as stored (and as recorded with each run): every field but the name, None left out."""
        return {k: v for k, v in asdict(self).items() if k != "name" and v is not None}

    @property
    def is_simulated(self) -> bool:
        """True if all three devices are ``sim://`` URLs."""
        return all(getattr(self, d).lower().startswith("sim://") for d in DEVICES)


@dataclass(frozen=True)
class RigFile:
    """The profiles in one file and which of them is the default (None: no default)."""

    rigs: Mapping[str, RigProfile]
    default: str | None = None

    def get(self, name: str | None) -> RigProfile:
        """The profile ``name``, or the default one when ``name`` is None."""
        if name is None:
            if self.default is None:
                raise ProfileError("no default rig; add one with `daq rig add NAME ... --default`")
            name = self.default
        try:
            return self.rigs[name]
        except KeyError:
            known = ", ".join(sorted(self.rigs)) or "none"
            raise ProfileError(f"no rig profile {name!r} (profiles: {known})") from None

    def with_rig(self, profile: RigProfile, *, make_default: bool = False) -> RigFile:
        """Return a copy with ``profile`` added or replaced (and made the default if asked, or if there is none)."""
        rigs = {**self.rigs, profile.name: profile}
        default = profile.name if make_default or self.default is None else self.default
        return RigFile(rigs, default)

    def without(self, name: str) -> RigFile:
        """Return a copy without rig ``name`` (ProfileError if there is none); it stops being the default."""
        self.get(name)
        rigs = {k: v for k, v in self.rigs.items() if k != name}
        return RigFile(rigs, None if self.default == name else self.default)


def rig_file_path(environ: Mapping[str, str] | None = None) -> Path:
    """``$SILOLAB_RIG_FILE``, else ``$XDG_CONFIG_HOME/silolab/rigs.toml`` (default ``~/.config``)."""
    env = os.environ if environ is None else environ
    if env.get("SILOLAB_RIG_FILE"):
        return Path(env["SILOLAB_RIG_FILE"]).expanduser()
    config = env.get("XDG_CONFIG_HOME") or str(Path(env.get("HOME") or Path.home()) / ".config")
    return Path(config).expanduser() / "silolab" / "rigs.toml"


def load(path: Path) -> RigFile:
    """Read the rig file at ``path`` (a missing file holds no profiles)."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return RigFile({})
    except OSError as exc:
        raise ProfileError(f"rig file {str(path)!r}: cannot read it ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"rig file {str(path)!r} is not valid TOML: {exc}") from None
    return parse(data, where=str(path))


def parse(data: Mapping[str, Any], *, where: str = "rig file") -> RigFile:
    """The rig file from its TOML data; unknown keys and wrong types are errors, never ignored."""
    unknown = sorted(set(data) - {"default", "rigs"})
    if unknown:
        raise ProfileError(f"{where}: unknown key(s) {unknown}; expected 'default' and [rigs.NAME] tables")
    tables = data.get("rigs", {})
    if not isinstance(tables, dict):
        raise ProfileError(f"{where}: 'rigs' must be tables [rigs.NAME]")
    fields = {"balance", "stepper", "tapper", "diameter_cm", "phi_w_deg"}
    rigs = {}
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ProfileError(f"{where}: rigs.{name} must be a table")
        extra = sorted(set(table) - fields)
        missing = sorted(set(DEVICES) - set(table))
        if extra or missing:
            raise ProfileError(f"{where}: rigs.{name}: " + "; ".join(
                ([f"unknown key(s) {extra}"] if extra else []) + ([f"missing {missing}"] if missing else [])))
        for key in ("diameter_cm", "phi_w_deg"):
            if key in table and (isinstance(table[key], bool) or not isinstance(table[key], int | float)):
                raise ProfileError(f"{where}: rigs.{name}.{key}={table[key]!r} is not a number")
        try:
            rigs[name] = RigProfile(name=name, **table)
        except ProfileError as exc:
            raise ProfileError(f"{where}: {exc}") from None
    default = data.get("default")
    if default is not None and default not in rigs:
        raise ProfileError(f"{where}: default = {default!r} names no [rigs.{default}] table")
    return RigFile(rigs, default)


def dumps(rig_file: RigFile) -> str:
    """The rig file as TOML (read back by tomllib to the same profiles; tests/test_daq/test_rig_profile.py)."""
    lines = ["# silolab rig profiles (`daq rig add/list/show/remove`); one [rigs.NAME] table per bench", ""]
    if rig_file.default is not None:
        lines += [f"default = {_toml_value(rig_file.default)}", ""]
    for name, profile in sorted(rig_file.rigs.items()):
        lines.append(f"[rigs.{name}]")  # names are bare keys (NAME), never quoted
        lines += [f"{key} = {_toml_value(value)}" for key, value in profile.settings().items()]
        lines.append("")
    return "\n".join(lines)


def save(rig_file: RigFile, path: Path) -> None:
    """Write ``rig_file`` to ``path`` atomically (a crash leaves the old file or the new, never half)."""
    text = dumps(rig_file)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    except OSError as exc:
        raise ProfileError(f"rig file {str(path)!r}: cannot write there ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _toml_value(value: object) -> str:
    """A TOML basic string, integer or float for ``value`` (the only types a profile holds)."""
    if isinstance(value, str):
        return '"' + "".join(_ESCAPES.get(c) or (f"\\u{ord(c):04X}" if ord(c) < 0x20 or ord(c) == 0x7F else c)
                             for c in value) + '"'
    if isinstance(value, bool):
        raise TypeError("a rig profile holds no booleans")
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float) and math.isfinite(value):
        return repr(value)  # shortest repr: reads back as the same double
    raise TypeError(f"cannot write {value!r} to a rig profile")
