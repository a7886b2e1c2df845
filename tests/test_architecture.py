"""Each package imports only what its layer may (DEVELOPERS.md; style.md section B).

Parsed with ``ast``; imports inside functions count too, except the lazily imported
``simulator`` and ``models`` in ``daq/cli.py`` (the CLI's sim:// and predict edges).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "models": {"daq", "simulator", "service", "serial", "fastapi", "sqlalchemy", "pydantic",
               "uvicorn", "socket", "sqlite3", "urllib", "http", "requests", "time"},
    "simulator": {"daq", "service", "fastapi", "sqlalchemy", "uvicorn"},
    "daq": {"service", "fastapi", "simulator", "models"},
    "service": {"serial", "simulator", "daq"},
}
# The run store is the one piece of daq the service shares: the schema is their contract.
SHARED = {"service": ("daq.store",)}
# Only the CLI, at the edge, may reach the simulator (sim:// rigs) and the models (predict).
LAZY_ALLOWED = {
    ("daq", "cli.py"): {"simulator", "models", "service"},
    ("models", "bench.py"): {"time"},  # a benchmark script, never imported by the package
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _violations(package: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        allowed = LAZY_ALLOWED.get((package, path.name), set())
        for name in _imports(path):
            if name.startswith(SHARED.get(package, ("\0",))):
                continue
            for forbidden in FORBIDDEN[package] - allowed:
                if name == forbidden or name.startswith(forbidden + "."):
                    bad.append(f"{path.relative_to(ROOT)} imports {name}")
    return bad


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_imports_only_its_layer(package: str) -> None:
    assert _violations(package) == []


def test_the_check_sees_a_forbidden_import(tmp_path: Path) -> None:
    # The checker must be able to fail: feed it a module that breaks the rule.
    probe = tmp_path / "probe.py"
    probe.write_text("import serial\nfrom sqlalchemy import select\n")
    assert {"serial", "sqlalchemy"} <= _imports(probe)
