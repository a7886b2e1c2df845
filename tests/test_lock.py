"""The lock (.ci/constraints.txt) pins every package that pyproject.toml asks for, in a version
that pyproject.toml allows: a dependency added without refreshing the lock would install unpinned."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

from packaging.requirements import Requirement

ROOT = Path(__file__).resolve().parents[1]


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def _pins() -> dict[str, str]:
    pins = {}
    for line in (ROOT / ".ci" / "constraints.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            name, _, version = line.partition("==")
            assert version, f"not an exact pin: {line!r}"
            pins[_normalise(name)] = version
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    groups = [project["dependencies"], *project.get("optional-dependencies", {}).values()]
    return [Requirement(spec) for group in groups for spec in group if not spec.startswith("silolab")]


def test_every_dependency_is_pinned_within_its_range() -> None:
    pins = _pins()
    for req in _requirements():
        name = _normalise(req.name)
        assert name in pins, f"{req.name} is in pyproject.toml, not in .ci/constraints.txt: run python -m scripts.lock"
        assert req.specifier.contains(pins[name], prereleases=True), \
            f"{req.name}=={pins[name]} in the lock is outside pyproject.toml's {req.specifier}"


def test_the_build_tools_are_pinned_too() -> None:
    pins = _pins()
    assert {"pip", "setuptools", "uv"} <= pins.keys()  # uv: the installer of .ci/run
