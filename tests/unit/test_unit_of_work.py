"""The unit of work (app/storage/unit_of_work.py), the one place transactions end, on SQLite and
PostgreSQL with the real migrations; and the layering it relies on (routes reach storage only
through services, and neither commits by hand)."""

from __future__ import annotations

import ast
import threading
import time
from pathlib import Path

import pytest
from sqlalchemy import func, select, text
from sqlalchemy.orm import Session, sessionmaker

from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade
from app.storage.models import WorkerRecord
from app.storage.unit_of_work import HeldTransaction, PendingWrites, compute, read, write

APP = Path(__file__).resolve().parents[2] / "app"


def workers(migrated: sessionmaker[Session]) -> int:
    with migrated() as session:
        return int(session.scalar(select(func.count()).select_from(WorkerRecord)) or 0)


def worker(name: str) -> WorkerRecord:
    return WorkerRecord(id=name, host="h", pid=1)


def test_a_read_that_wrote_is_refused_and_rolled_back(migrated: sessionmaker[Session]) -> None:
    with migrated() as session:
        with pytest.raises(PendingWrites), read(session):
            session.add(worker("w"))
        assert not session.in_transaction()
        with pytest.raises(PendingWrites), read(session), write(session):
            pass  # a write may not start inside a read
        session.add(worker("x"))  # a write outside any block ...
        with pytest.raises(PendingWrites):
            compute(session)  # ... is not ended as a read before slow work
    assert workers(migrated) == 0


def test_nested_blocks_commit_once_when_the_outermost_leaves(migrated: sessionmaker[Session]) -> None:
    with migrated() as session:
        with write(session):
            with write(session):
                session.add(worker("inner"))
            assert session.in_transaction()  # the inner block did not commit: the caller's writes go together
            with read(session):
                assert session.get(WorkerRecord, "inner") is not None
            assert session.in_transaction()
            session.add(worker("outer"))
        assert not session.in_transaction()
        with pytest.raises(ValueError), write(session):
            session.add(worker("lost"))
            session.flush()
            raise ValueError("a use case that fails half way")
        assert not session.in_transaction()
    with migrated() as other:
        assert {w.id for w in other.scalars(select(WorkerRecord))} == {"inner", "outer"}


def test_slow_work_inside_a_block_is_refused(migrated: sessionmaker[Session]) -> None:
    with migrated() as session:
        for block in (read, write):
            with block(session):
                session.execute(text("SELECT 1"))
                with pytest.raises(HeldTransaction):
                    compute(session)
        session.execute(text("SELECT 1"))  # a query outside any block ...
        assert session.in_transaction()
        compute(session)  # ... is ended before the slow work
        assert not session.in_transaction()


def test_compute_frees_sqlite_write_turn_for_other_threads(tmp_path: Path) -> None:
    """On SQLite an open read holds the process's write turn (app/storage/db.py): another thread's
    write waits for it, and runs at once after ``compute``."""
    engine = make_engine(f"sqlite:///{tmp_path / 'turn.db'}")
    upgrade(engine)
    sessions = make_session_factory(engine)
    wrote = threading.Event()

    def write_a_worker() -> None:
        with sessions() as session, write(session):
            session.add(worker("other"))
        wrote.set()

    try:
        with sessions() as session:
            session.execute(text("SELECT 1"))
            writer = threading.Thread(target=write_a_worker)
            writer.start()
            time.sleep(0.5)
            assert not wrote.is_set(), "the read should hold the turn (else this test shows nothing)"
            compute(session)
            assert wrote.wait(5), "the write still waited after compute ended the read"
            writer.join(5)
    finally:
        engine.dispose()


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
        elif isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
    return names


def _calls(path: Path, methods: set[str]) -> list[str]:
    tree = ast.parse(path.read_text())
    return [
        f"{path.name}:{node.lineno} .{node.func.attr}()"
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in methods
    ]


def test_routes_reach_storage_only_through_services_and_nobody_ends_transactions_by_hand() -> None:
    routes = sorted((APP / "api" / "routes").glob("*.py"))
    assert routes
    storage = {f"{p}: {m}" for p in routes for m in _imports(p) if m == "app.storage" or m.startswith(("app.storage.", "sqlalchemy"))}
    assert not storage, f"routes import storage directly: {sorted(storage)}"
    ends = {"commit", "rollback", "close", "begin"}
    hand_placed = [c for p in [*routes, *sorted((APP / "services").glob("*.py"))] for c in _calls(p, ends)]
    assert not hand_placed, f"transaction ends outside app/storage/unit_of_work.py: {hand_placed}"
    assert not [p for p in APP.rglob("*.py") if "end_read" in p.read_text()]
