"""Fixtures for the whole suite."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _no_user_rig_profiles(tmp_path_factory, monkeypatch):
    """Point ``daq``'s rig-profile file at an empty place, so that a developer's own rigs.toml
    (a default rig) cannot change what a test's ``daq run`` does; subprocesses inherit it."""
    monkeypatch.setenv("SILOLAB_RIG_FILE", str(tmp_path_factory.mktemp("rigs") / "rigs.toml"))


@pytest.fixture(autouse=True)
def _own_store_check_cache(tmp_path_factory, monkeypatch):
    """Keep the answers of the store's structural check (``daq.store.engine.check_cache_dir``) in the
    test's own folder, not in the user's cache; subprocesses inherit it."""
    monkeypatch.setenv("SILOLAB_CHECK_CACHE", str(tmp_path_factory.mktemp("store-checks")))


# --- the real rig (tests marked hardware) -------------------------------------------------------------

DEVICES = ("balance", "stepper", "tapper")


def pytest_addoption(parser):
    group = parser.getgroup("silolab", "the real rig (tests marked hardware)")
    for device in DEVICES:
        group.addoption(f"--{device}", metavar="PORT", default=None,
                        help=f"the {device}'s port (a device path such as /dev/ttyUSB0, or a sim:// URL); "
                             f"the hardware tests that need it are skipped without it")


# Tests the quick subset measured slow, one node id a line (scripts/slow_tests.py says how to refresh it).
MEASURED_SLOW = frozenset(
    line.strip() for line in (Path(__file__).parent / "data" / "slow_tests.txt").read_text().splitlines()
    if line.strip() and not line.startswith("#"))

# Seconds per test module in a measured run (scripts/test_order.py): under xdist the long ones start first.
MODULE_SECONDS = {
    path: float(seconds)
    for seconds, path in (line.split() for line in (Path(__file__).parent / "data" / "module_seconds.txt")
                          .read_text().splitlines() if line.strip() and not line.startswith("#"))}


def _longest_modules_first(items) -> None:
    """Order modules by their measured seconds, longest first, keeping each module's own order: the
    worksteal scheduler then ends the run on short tests instead of one long module on one worker."""
    first_seen: dict[str, int] = {}
    for index, item in enumerate(items):
        first_seen.setdefault(item.nodeid.split("::", 1)[0], index)

    def key(item) -> tuple[float, int]:
        module = item.nodeid.split("::", 1)[0]
        return -MODULE_SECONDS.get(module, 0.0), first_seen[module]

    items.sort(key=key)  # stable: within a module, collection order


def pytest_collection_modifyitems(config, items):
    """``@pytest.mark.hardware("balance", ...)`` names the devices a test needs: without their
    ports on the command line it is skipped, so the suite never touches a serial port by itself.
    A test listed in tests/data/slow_tests.txt is marked slow (out of ``-m "not slow"``, still in CI).
    In an xdist worker (``-n 3``), the longest modules go first (every worker sorts alike)."""
    if hasattr(config, "workerinput"):
        _longest_modules_first(items)
    for item in items:
        if item.nodeid in MEASURED_SLOW:
            item.add_marker(pytest.mark.slow)
        marker = item.get_closest_marker("hardware")
        if marker is None:
            continue
        missing = [d for d in marker.args if not config.getoption(d)]
        if missing:
            item.add_marker(pytest.mark.skip(reason="needs the real rig: " + " ".join(f"--{d} PORT" for d in missing)))


@pytest.fixture
def rig_port(request):
    """``rig_port("balance")``: the port given on the command line for that device."""
    def port(device: str) -> str:
        url = request.config.getoption(device)
        assert url, f"--{device} not given (mark the test hardware({device!r}))"
        if url.lower().startswith("sim://"):
            import simulator  # noqa: F401  (registers the sim:// scheme with pyserial)
        return url
    return port
