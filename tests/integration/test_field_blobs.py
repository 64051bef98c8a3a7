"""Issue 18: identical concurrent uploads on PostgreSQL left an orphan field blob (2 of 3 rounds).

Both requests missed each other's uncommitted field, both stored the file's blob, and the loser's
insert of the field failed on the unique spec hash: its blob, flushed outside the savepoint, was
committed with nothing pointing at it. Here the race is made certain instead of likely: the second
request's insert waits on PostgreSQL's unique index for the first transaction, which then commits.
Real PostgreSQL, the real migrations, the real import and store (failed on the code before the fix).
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest
from sqlalchemy import func, select

from app.services.fields import store_field
from app.services.gridded import NETCDF
from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade
from app.storage.models import Blob, FieldRecord
from app.storage.unit_of_work import write
from tests.integration.conftest import Database, postgres_available
from tests.integration.real_fields import BOX, TIME, currents_file


def test_the_loser_of_an_identical_upload_race_stores_no_blob(tmp_path: Path) -> None:
    if not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    database = Database("postgresql", tmp_path)
    engine = make_engine(database.url)
    try:
        upgrade(engine)
        sessions = make_session_factory(engine)
        data = currents_file(tmp_path / "c.nc").read_bytes()
        request = {"source": "netcdf", "bbox": BOX, "time": TIME}
        prepared = NETCDF.build(NETCDF.spec(request, data), data, 250_000)
        answers: dict[str, Any] = {}
        with sessions() as first, sessions() as second:
            with write(first):  # as a job's inline field: committed with the caller's writes, when this block leaves
                winner, created = store_field(first, prepared, request)  # inserted, not yet committed
                assert created

                def race() -> None:
                    answers["loser"] = store_field(second, prepared, request)  # its own write block: committed

                thread = threading.Thread(target=race)
                thread.start()
                thread.join(1.0)
                assert thread.is_alive(), "the second insert should wait on the unique spec hash"
            thread.join(30)
            assert not thread.is_alive()
        loser, loser_created = answers["loser"]
        assert not loser_created and loser.id == winner.id
        with sessions() as session:
            blobs = session.scalar(select(func.count()).select_from(Blob).where(Blob.kind == "field"))
            fields = session.scalars(select(FieldRecord)).all()
            assert len(fields) == 1 and blobs == 1, f"{blobs} field blobs for {len(fields)} field(s)"
            assert fields[0].data_blob_id is not None and session.get(Blob, fields[0].data_blob_id) is not None
    finally:
        engine.dispose()
        database.drop()
