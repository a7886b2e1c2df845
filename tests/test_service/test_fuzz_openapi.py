"""Property-based fuzzing of every operation against the service's own OpenAPI schema.

Schemathesis generates valid and invalid requests (bodies, queries, path ids) from the
schema; whatever it sends, the service must never answer with a 5xx, and every reply must be
one the schema declares: its status code, its content type, its headers and its body shape
(so ``/docs`` cannot drift from what is served).  It runs on a real
SQLite file holding a small campaign, with the write token, so that writes and analysis
paths are exercised, not only the 401/403 guards.  ``/events`` (an endless stream) is
covered by test_live.py instead.
"""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)
from sqlalchemy.orm import Session

from daq.store import make_engine
from service.main import create_app
from service.settings import Settings
from tests.test_service.conftest import AUTH, TOKEN
from tests.test_service.factories import janssen_campaign

pytestmark = pytest.mark.slow  # see pyproject.toml: `pytest -m "not slow"` is the quick subset


CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_headers_conformance,
          response_schema_conformance]


@pytest.fixture(scope="module")
def fuzz_app(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('fuzz') / 'silolab.db'}"
    engine = make_engine(url)
    with Session(engine) as session:
        janssen_campaign(session, masses_g=(10, 40, 80, 160))
        janssen_campaign(session, masses_g=(10, 40, 80, 160), overload_g=30.0)
        session.commit()
    engine.dispose()
    return create_app(Settings(db_url=url, token=TOKEN, max_body_bytes=64 * 1024))


def _labels() -> list[str]:
    # Collected from the schema itself, so a new route is fuzzed without editing this file.
    spec = create_app(Settings(db_url="sqlite://", token=TOKEN)).openapi()
    ops = (r.ok() for r in schemathesis.openapi.from_dict(spec).get_all_operations())
    return [op.label for op in ops if op.path != "/events"]


@pytest.fixture(scope="module")
def fuzz_schema(fuzz_app):
    return schemathesis.openapi.from_asgi("/openapi.json", fuzz_app)


@pytest.mark.parametrize("label", _labels())
def test_no_server_error_for_any_input(fuzz_schema, label):
    operation = fuzz_schema.find_operation_by_label(label)

    # /fits?intervals=calibrated refits every model 59 times (tens of seconds, more than a request's 10 s
    # timeout here, by design: it is asked for explicitly); test_profile_intervals.py serves it for real
    @given(case=operation.as_strategy().filter(lambda c: (c.query or {}).get("intervals") != "calibrated"))
    @settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True,
              database=None)
    def fuzz(case) -> None:
        case.call_and_validate(headers=AUTH, checks=CHECKS)

    fuzz()
