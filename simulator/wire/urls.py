"""Parsing of ``sim://RIG/DEVICE?scene=SCENE&seed=N&realtime=1`` URLs.

``scene``, ``seed`` and ``realtime`` may be left out: a new rig then gets the defaults
(``ideal``, 0, simulated time), an existing one is joined as it is. Anything else in the URL
is an error whose message lists what is valid.
"""

from __future__ import annotations

import urllib.parse
from dataclasses import dataclass

DEVICES = ("balance", "stepper", "tapper")
OPTIONS = ("scene", "seed", "realtime")
FORM = "sim://RIG/DEVICE?scene=SCENE&seed=N[&realtime=1]"


class SimUrlError(ValueError):
    """A sim:// URL is malformed; the message shows the expected form and valid values."""


@dataclass(frozen=True)
class SimUrl:
    """The parts of a sim:// URL (None where the URL leaves a value out)."""

    rig: str
    device: str
    scene: str | None
    seed: int | None
    realtime: bool | None


def parse_sim_url(url: str) -> SimUrl:
    """Return the parts of a sim:// URL, or raise SimUrlError saying what is wrong."""
    parts = urllib.parse.urlsplit(url)
    if parts.scheme.lower() != "sim":
        raise SimUrlError(f"{url!r} is not a sim:// URL; expected {FORM}")
    rig = urllib.parse.unquote(parts.netloc)
    device = parts.path.strip("/")
    if not rig:
        raise SimUrlError(f"{url!r} names no rig; expected {FORM}")
    if device not in DEVICES:
        raise SimUrlError(f"{url!r}: unknown device {device!r}; valid devices: {', '.join(DEVICES)}")
    if parts.fragment:
        raise SimUrlError(f"{url!r}: unexpected '#{parts.fragment}'; expected {FORM}")
    options = _options(url, parts.query)
    return SimUrl(rig, device, options.get("scene"), _seed(url, options.get("seed")),
                  _flag(url, options.get("realtime")))


def parse_rig_urls(urls: dict[str, str]) -> SimUrl:
    """Return the one simulated rig that a balance, stepper and tapper URL name together.

    ``urls`` maps each of DEVICES to its sim:// URL; raise SimUrlError when one is malformed or
    when they do not all name the same rig, scene, seed and clock (a rig profile of sim:// ports)."""
    parts = [parse_sim_url(urls[d]) for d in DEVICES]
    if len({(p.rig, p.scene, p.seed, p.realtime) for p in parts}) != 1:
        raise SimUrlError("its three sim:// URLs must name one rig, scene and seed")
    return parts[0]


def _options(url: str, query: str) -> dict[str, str]:
    pairs = urllib.parse.parse_qsl(query, keep_blank_values=True)
    options: dict[str, str] = {}
    for key, value in pairs:
        if key not in OPTIONS:
            raise SimUrlError(f"{url!r}: unknown option {key!r}; valid options: {', '.join(OPTIONS)}")
        if key in options:
            raise SimUrlError(f"{url!r}: option {key!r} given twice")
        options[key] = value
    return options


def _seed(url: str, text: str | None) -> int | None:
    if text is None:
        return None
    if not text.isdigit():
        raise SimUrlError(f"{url!r}: seed={text!r} must be a whole number >= 0")
    return int(text)


def _flag(url: str, text: str | None) -> bool | None:
    if text is None:
        return None
    if text.lower() in ("1", "true", "yes"):
        return True
    if text.lower() in ("0", "false", "no"):
        return False
    raise SimUrlError(f"{url!r}: realtime={text!r} must be 1 or 0")


def build_sim_url(rig: str, device: str, scene: str, seed: int, realtime: bool) -> str:
    """Return the canonical URL of one device of a rig."""
    query = urllib.parse.urlencode({"scene": scene, "seed": seed} | ({"realtime": 1} if realtime else {}))
    return f"sim://{urllib.parse.quote(rig, safe='')}/{device}?{query}"
