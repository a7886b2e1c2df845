"""The drivers the rig opens implement the procedure's protocols (``daq.interfaces``).

``Devices`` is typed with the protocols, so this is what lets another driver stand in: every
protocol member must exist on the opened driver, and every method must take the protocol's
parameters (same names and kinds; any extra parameter of the driver has a default).
"""

from __future__ import annotations

import inspect

import pytest

from daq import interfaces


def _members(protocol: type) -> dict[str, object]:
    found: dict[str, object] = {}
    for klass in reversed(protocol.__mro__):
        if klass is object or klass.__name__ in ("Protocol", "Generic"):
            continue
        found.update({k: v for k, v in vars(klass).items() if not k.startswith("_")})
    return found


def _accepts(driver_method, protocol_method) -> list[str]:
    wanted = [p for p in inspect.signature(protocol_method).parameters.values() if p.name != "self"]
    have = inspect.signature(driver_method).parameters
    problems = [f"no parameter {p.name}" for p in wanted if p.name not in have or have[p.name].kind != p.kind]
    problems += [f"extra parameter {name} has no default" for name, p in have.items()
                 if name not in {w.name for w in wanted} and p.default is inspect.Parameter.empty
                 and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    return problems


@pytest.mark.parametrize(("device", "protocol"), [("balance", interfaces.MassSensor), ("stage", interfaces.Stage),
                                                  ("tapper", interfaces.TapperGauge)])
def test_each_opened_driver_has_every_member_of_its_protocol(sim_rig, device, protocol):
    _, bench = sim_rig("ideal")
    driver = getattr(bench.devices, device)
    problems = []
    for name, member in _members(protocol).items():
        if not hasattr(driver, name):
            problems.append(f"{type(driver).__name__} has no {name}")
        elif inspect.isfunction(member):
            problems += [f"{type(driver).__name__}.{name}: {p}" for p in _accepts(getattr(driver, name), member)]
    assert problems == []
    assert driver.channel.traffic_error is None and driver.link_stats.recovered == 0


def test_the_check_sees_a_missing_parameter():
    class Wrong:
        def move_by_um(self, distance_um: float) -> float:
            return distance_um

    assert _accepts(Wrong().move_by_um, interfaces.Stage.move_by_um) == [
        "no parameter dz_um", "extra parameter distance_um has no default"]


def test_the_store_writer_has_every_member_of_the_procedure_s_recorder(store):
    # The procedure writes a run only through RunRecorder; the store's writer is what it is given.
    writer = store[1]
    problems = []
    for name, member in _members(interfaces.RunRecorder).items():
        if not hasattr(writer, name):
            problems.append(f"RunWriter has no {name}")
        elif inspect.isfunction(member):
            problems += [f"RunWriter.{name}: {p}" for p in _accepts(getattr(writer, name), member)]
    assert problems == []
    # what the procedure catches must be exceptions, among them a full disk (OSError)
    assert all(issubclass(e, Exception) for e in writer.store_errors) and OSError in writer.store_errors
