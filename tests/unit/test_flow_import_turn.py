"""Waiting for another thread's import of a field does not hold SQLite's write turn.

The first request on a gridded field imports it (``flow_of``, once per process); a second
request on the same field waits for that import. It used to wait inside its read transaction,
which on SQLite holds the process's write turn (app/storage/db.py): every database user of the
process, the worker's heartbeat too, stood still for the whole import. Here the import is held
on the process's real HDF5 lock, so the wait is certain and as long as the test wants."""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

from sqlalchemy import text

from app.domain.fields.hdf5 import hdf5_access
from app.services.fields import _flows, flow_of
from app.services.gridded import create_upload_field
from app.settings import Settings
from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade
from app.storage.models import FieldRecord
from tests.unit.currents_files import write_currents


def _waits_on_hdf5(thread: threading.Thread) -> bool:
    frame = sys._current_frames().get(thread.ident or -1)
    while frame is not None:
        if frame.f_code.co_name == "hdf5_access":
            return True
        frame = frame.f_back
    return False


def test_a_request_waiting_for_an_import_leaves_the_write_turn_free(tmp_path: Path) -> None:
    engine = make_engine(f"sqlite:///{tmp_path / 'turn.db'}")
    upgrade(engine)
    sessions = make_session_factory(engine)
    data = write_currents(tmp_path / "currents.nc").read_bytes()
    with sessions() as session:
        record, _ = create_upload_field(session, Settings(), {"bbox": [-45.5, -27.5, -44.5, -27.0], "time": "2024-03-01T11:00"}, data)
        field_id = record.id
    _flows.clear()  # as in a fresh process: the first request imports it
    flows: list[object] = []

    def request_on_the_field() -> None:
        with sessions() as session:
            stored = session.get(FieldRecord, field_id)
            assert stored is not None
            flows.append(flow_of(session, stored))

    wrote = threading.Event()

    def write() -> None:
        with sessions.begin() as session:
            session.execute(text("UPDATE fields SET name = name WHERE id = :id"), {"id": field_id})
        wrote.set()

    with hdf5_access():  # the import cannot finish until this block ends
        importing = threading.Thread(target=request_on_the_field)
        importing.start()
        deadline = time.monotonic() + 10
        while not _waits_on_hdf5(importing) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert _waits_on_hdf5(importing), "the first request never reached the import"
        waiting = threading.Thread(target=request_on_the_field)
        waiting.start()
        time.sleep(0.3)  # the second request is now waiting for the first one's import
        writer = threading.Thread(target=write)
        writer.start()
        free = wrote.wait(3)
    for thread in (importing, waiting, writer):
        thread.join(40)
    assert free, "a write waited for another thread's import: the waiting request held the write turn"
    assert len(flows) == 2 and flows[0] is flows[1]
