"""What ``SessionRoute`` does after every endpoint (``end_transaction``, app/storage/unit_of_work.py), on a real
PostgreSQL whose connection breaks under a read: a route that caught the error (``/readyz``) has
answered already, so ending its read must neither raise nor leave the session unusable."""

from __future__ import annotations

from pathlib import Path

import psycopg
import pytest
from sqlalchemy import text
from sqlalchemy.exc import OperationalError

from app.storage.db import make_engine, make_session_factory
from app.storage.unit_of_work import end_transaction
from tests.integration.conftest import PG_ADMIN, Database, postgres_available


def test_ending_a_read_whose_connection_broke_neither_raises_nor_sticks(tmp_path: Path) -> None:
    if not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    database = Database("postgresql", tmp_path)
    engine = make_engine(database.url)
    sessions = make_session_factory(engine)
    try:
        with sessions() as session:
            backend_pid = session.execute(text("SELECT pg_backend_pid()")).scalar_one()
            with psycopg.connect(PG_ADMIN, autocommit=True) as admin:
                admin.execute("SELECT pg_terminate_backend(%s)", (backend_pid,))
            with pytest.raises(OperationalError):
                session.execute(text("SELECT 1"))  # as /readyz does, the route catches this and answers 503
            end_transaction(session, failed=False)
            assert not session.in_transaction()
            assert session.execute(text("SELECT 1")).scalar_one() == 1  # a fresh connection: the session goes on
            end_transaction(session, failed=False)
            assert not session.in_transaction()
    finally:
        engine.dispose()
        database.drop()
