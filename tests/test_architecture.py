"""Each package imports only what its layer may (CONTRIBUTING.md, 'Layout and import rules').

Parsed with ``ast``; imports inside functions count too.  The exceptions: the ``daq`` CLI
(the ``daq/cli/`` folder) may import ``models``, ``simulator`` and ``service`` inside
functions (lazily), so that driving real hardware never loads them; the Bluesky extra
(``daq/bluesky/``) is the one place that imports Bluesky (``bluesky``, ``ophyd_async``,
``event_model``), may import ``simulator`` lazily for ``sim=SCENE`` rigs, and is imported by no
other module of the packages, the benchmarks or the scripts.

Two rules on the whole import graph of the four packages (module-level and lazy imports alike):
it has no cycle, and no module outside ``service`` imports the service except the CLI's.

Inside ``daq``, the rig and the run are kept apart: ``daq/procedure/`` sequences a fill through
``daq.interfaces`` and knows no database and no port (no SQLAlchemy, of the store only the run
record's plain modules, no driver, no ``daq.rig``); ``daq/rig/`` is the one place outside the
drivers themselves that imports them, i.e. that opens ports.
"""

from __future__ import annotations

import ast
import subprocess
import sys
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
CLI_LAZY = {"simulator", "models", "service"}
# The optional Bluesky extra: only daq/bluesky imports it, and only it reaches the simulator besides the CLI.
BLUESKY = {"bluesky", "ophyd_async", "event_model"}
BLUESKY_LAZY = {"simulator"}
for _forbidden in FORBIDDEN.values():
    _forbidden |= BLUESKY | {"daq.bluesky"}
# The procedure's one view of the store: the run record, plain dataclasses and rules, no database.
STORE_RECORD = ("daq.store.record", "daq.store.plausibility", "daq.store.plate")
PROCEDURE_FORBIDDEN = {"sqlalchemy", "sqlite3", "psycopg", "serial", "daq.instruments", "daq.rig"}


def _is_cli_module(package: str, path: Path) -> bool:
    return package == "daq" and (ROOT / "daq" / "cli") in path.parents


def _is_bluesky_module(package: str, path: Path) -> bool:
    return package == "daq" and (ROOT / "daq" / "bluesky") in path.parents


def _imports(path: Path, *, top_level_only: bool = False) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    nodes = tree.body if top_level_only else ast.walk(tree)
    names: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _violations(package: str) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        allowed: set[str] = set()
        if _is_cli_module(package, path):
            top = _imports(path, top_level_only=True)
            bad += [f"{path.relative_to(ROOT)} imports {n} at module level (import it lazily)"
                    for n in top if n.split(".")[0] in CLI_LAZY]
            allowed = allowed | CLI_LAZY
        if _is_bluesky_module(package, path):
            top = _imports(path, top_level_only=True)
            bad += [f"{path.relative_to(ROOT)} imports {n} at module level (import it lazily)"
                    for n in top if n.split(".")[0] in BLUESKY_LAZY]
            allowed = allowed | BLUESKY_LAZY | BLUESKY | {"daq.bluesky"}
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


@pytest.mark.parametrize("folder", ["benchmarks", "scripts"])
def test_no_benchmark_or_script_imports_the_bluesky_extra(folder: str) -> None:
    bad = [f"{path.relative_to(ROOT)} imports {name}" for path in sorted((ROOT / folder).rglob("*.py"))
           for name in _imports(path) if name.split(".")[0] in BLUESKY or name.startswith("daq.bluesky")]
    assert bad == []


def test_the_check_sees_a_bluesky_import_outside_the_extra(tmp_path: Path) -> None:
    probe = tmp_path / "daq" / "procedure" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("def f():\n    from ophyd_async.core import StandardReadable\n    import daq.bluesky\n")
    names = _imports(probe)
    assert {"ophyd_async.core", "daq.bluesky"} <= names
    assert {n for n in names for f in FORBIDDEN["daq"] if n == f or n.startswith(f + ".")} == names


@pytest.mark.slow  # a fresh interpreter importing the CLI and the store: a few seconds on a loaded machine
def test_acquiring_and_storing_load_no_bluesky_module() -> None:
    # At run time too: the CLI, the procedure, the drivers and the store leave Bluesky unloaded,
    # installed or not (daq --help start-up is unchanged by the extra).
    code = ("import sys, daq.cli, daq.cli.run, daq.procedure.fill, daq.rig.bench, daq.store.writer\n"
            f"print(sorted(m for m in sys.modules if m.split('.')[0] in {sorted(BLUESKY)!r} "
            "or m.startswith('daq.bluesky')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


def _procedure_violations(root: Path = ROOT) -> list[str]:
    bad = []
    for path in sorted((root / "daq" / "procedure").rglob("*.py")):
        for name in sorted(_imports(path)):
            if name.startswith("daq.store") and name not in STORE_RECORD:
                bad.append(f"{path.relative_to(root)} imports {name} (of the store, only {', '.join(STORE_RECORD)})")
            bad += [f"{path.relative_to(root)} imports {name}" for f in PROCEDURE_FORBIDDEN
                    if name == f or name.startswith(f + ".")]
    return bad


def test_the_procedure_knows_no_database_and_no_port() -> None:
    assert _procedure_violations() == []


def test_the_store_record_the_procedure_reads_imports_no_database() -> None:
    # The allowance above is only honest if those modules are the plain record.
    bad = [f"{module} imports {name}" for module in STORE_RECORD
           for name in _imports(ROOT / Path(*module.split(".")).with_suffix(".py"))
           if name.split(".")[0] in {"sqlalchemy", "sqlite3", "psycopg"} or
           (name.startswith("daq.store") and name not in STORE_RECORD)]
    assert bad == []


def test_the_procedure_check_sees_the_store_s_engine_and_a_driver(tmp_path: Path) -> None:
    probe = tmp_path / "daq" / "procedure" / "probe.py"
    probe.parent.mkdir(parents=True)
    probe.write_text("from sqlalchemy.exc import SQLAlchemyError\nfrom daq.store.writer import RunWriter\n"
                     "from daq.store.record import RunStatus\n"
                     "def f():\n    from daq.instruments.stepper.driver import GrblStepper\n")
    where = probe.relative_to(tmp_path)
    assert sorted(_procedure_violations(tmp_path)) == [
        f"{where} imports daq.instruments.stepper.driver",
        f"{where} imports daq.store.writer (of the store, only " + ", ".join(STORE_RECORD) + ")",
        f"{where} imports sqlalchemy.exc"]


@pytest.mark.slow  # a fresh interpreter
def test_importing_the_procedure_loads_no_database_and_no_port() -> None:
    # At run time too: the store's package loads its engine lazily (daq/store/__init__.py), so the
    # record the procedure reads brings neither SQLAlchemy nor a driver with it.
    code = ("import sys, daq.procedure.fill, daq.procedure.campaign, daq.procedure.devices\n"
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('sqlalchemy', 'serial') "
            "or m.startswith(('daq.instruments', 'daq.rig', 'daq.store.engine', 'daq.store.writer'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == "[]"


PACKAGES = ("daq", "models", "service", "simulator")


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph(root: Path = ROOT, packages: tuple[str, ...] = PACKAGES) -> dict[str, set[str]]:
    """Module -> the modules of ``packages`` it imports (at module level or inside functions).

    Relative imports are resolved; ``from package import name`` counts as importing the submodule
    ``package.name`` where there is one, else the package itself.
    """
    paths = {_module_name(p, root): p for pkg in packages for p in sorted((root / pkg).rglob("*.py"))}
    graph: dict[str, set[str]] = {name: set() for name in paths}
    for name, path in paths.items():
        package = name if path.name == "__init__.py" else name.rpartition(".")[0]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in paths else base for a in node.names]
            else:
                continue
            for target in targets:
                while target and target not in paths:  # import a.b.c where only a.b is ours
                    target = target.rpartition(".")[0]
                if target and target != name:
                    graph[name].add(target)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_import_graph_of_the_packages_has_no_cycle() -> None:
    # Lazy imports inside functions count: a cycle hidden in a function is still two modules that
    # cannot be understood (or moved) one without the other.
    assert _cycles(_import_graph()) == []


def test_the_cycle_check_sees_a_cycle(tmp_path: Path) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from . import b\n")
    (pkg / "b.py").write_text("def f():\n    from pkg.a import g\n")
    (pkg / "c.py").write_text("import pkg.a\n")
    graph = _import_graph(tmp_path, ("pkg",))
    assert graph["pkg.a"] == {"pkg.b"} and graph["pkg.b"] == {"pkg.a"}
    assert _cycles(graph) == [["pkg.a", "pkg.b"]]


def test_only_the_cli_imports_the_service() -> None:
    graph = _import_graph()
    importers = sorted(name for name, targets in graph.items() if not name.startswith("service")
                       and any(t == "service" or t.startswith("service.") for t in targets))
    assert importers and all(name.startswith("daq.cli.") for name in importers), importers


def test_only_the_rig_opens_ports() -> None:
    # The drivers (and the transport under them) are imported only by each other and by daq/rig/,
    # which opens a bench from its URLs; the CLI and the Bluesky plan go through daq.rig.
    graph = _import_graph()
    importers = sorted(name for name, targets in graph.items() if not name.startswith("daq.instruments")
                       and any(t.startswith("daq.instruments") for t in targets))
    assert importers and all(name.startswith("daq.rig.") for name in importers), importers
    # and nothing else in daq reaches pyserial itself
    serial_users = [str(path.relative_to(ROOT)) for path in sorted((ROOT / "daq").rglob("*.py"))
                    if (ROOT / "daq" / "instruments") not in path.parents
                    and any(n == "serial" or n.startswith("serial.") for n in _imports(path))]
    assert serial_users == []
