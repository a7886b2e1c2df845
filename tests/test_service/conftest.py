"""Fixtures: a real SQLite file in tmp_path, and the app on it (lifespan running)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy.orm import Session

from daq.store import make_engine
from service.main import create_app
from service.settings import Settings

TOKEN = "s3cret-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


@pytest.fixture
def db_url(tmp_path) -> str:
    return f"sqlite:///{tmp_path / 'silolab.db'}"


@pytest.fixture
def store(db_url) -> Iterator[Session]:
    """A session on the same file the service reads; commit to make rows visible to it."""
    engine = make_engine(db_url)
    with Session(engine) as session:
        yield session
    engine.dispose()


def make_client(db_url: str, **settings) -> TestClient:
    return TestClient(create_app(Settings(db_url=db_url, poll_s=0.05, **settings)))


@pytest.fixture
def client(db_url) -> Iterator[TestClient]:
    with make_client(db_url, token=TOKEN) as c:
        yield c
