"""Fixtures of the storage tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from sqlalchemy.orm import Session, sessionmaker

from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade
from tests.integration.conftest import Database, postgres_available


@pytest.fixture(params=["sqlite", "postgresql"])
def migrated(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[sessionmaker[Session]]:
    """Sessions on the real migrations: a SQLite file, or a PostgreSQL schema of its own."""
    if request.param == "postgresql" and not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    db = Database(request.param, tmp_path)
    request.addfinalizer(db.drop)
    engine = make_engine(db.url)
    upgrade(engine)
    yield make_session_factory(engine)
    engine.dispose()
