"""Engines and sessions. SQLite gets WAL, a busy timeout and ``BEGIN IMMEDIATE`` so that
concurrent writers wait for each other instead of failing on a lock upgrade.

SQLite's busy handler polls, sleeping up to 100 ms between tries, so under contention a waiter
can lose the lock again and again (40 threads of 5 ms transactions: p99 wait 3.3 s). So within one process the
transactions queue first, in arrival order (``WriterQueue``); SQLite's busy timeout remains for
other processes (the CLI). ``python bench/bench_sqlite_queue.py`` measures both.

The price: on SQLite every transaction, a read too, holds the write lock. So no transaction
stays open across slow work, and writes are short: services end their transactions only through
the unit of work (app/storage/unit_of_work.py). Routes end whatever is left in the endpoint's own
call (``end_transaction``, app/api/deps.py): waiting for a pool thread with the turn held
deadlocked a burst."""

from __future__ import annotations

import logging
import sqlite3
import sys
import threading
import time
import traceback
from collections import deque
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy import exc as sa_exc
from sqlalchemy.engine import make_url
from sqlalchemy.orm import ORMExecuteState, Session, SessionTransaction, sessionmaker

log = logging.getLogger("flowroute.db")

SQLITE_BUSY_TIMEOUT_S = 30
WROTE = "flowroute_wrote"
"""``session.info`` key: the open transaction has flushed or executed a write."""


def make_engine(url: str) -> Engine:
    """An engine for ``url``; the SQLite file's folder is created if needed."""
    parsed = make_url(url)
    if parsed.get_backend_name() != "sqlite":
        return create_engine(url, pool_size=10, max_overflow=20, pool_pre_ping=True)
    if parsed.database and parsed.database != ":memory:":
        from pathlib import Path

        Path(parsed.database).expanduser().resolve().parent.mkdir(parents=True, exist_ok=True)
    engine = create_engine(url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S, "check_same_thread": False}, pool_size=10, max_overflow=30)

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        # Let SQLAlchemy, not pysqlite, decide when transactions begin.
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_S * 1000}")
        cursor.close()

    writers = WriterQueue()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Any) -> None:
        dbapi_connection = connection.connection.dbapi_connection
        if not writers.enter(dbapi_connection, SQLITE_BUSY_TIMEOUT_S):
            holder = writers.describe_holder()
            log.warning("no SQLite turn within %d s: %s", SQLITE_BUSY_TIMEOUT_S, holder)
            raise sa_exc.OperationalError(
                "BEGIN IMMEDIATE",
                None,
                sqlite3.OperationalError(
                    f"database is locked: no turn among this process's transactions within {SQLITE_BUSY_TIMEOUT_S} s ({holder.splitlines()[0]})"
                ),
            )
        try:
            connection.exec_driver_sql("BEGIN IMMEDIATE")
        except BaseException:
            writers.leave(dbapi_connection)
            raise

    @event.listens_for(engine, "commit")
    def _on_commit(connection: Any) -> None:
        connection.exec_driver_sql("COMMIT")  # here, so the next in the queue starts after it (pysqlite's commit is then a no-op)
        writers.leave(connection.connection.dbapi_connection)

    @event.listens_for(engine, "rollback")
    def _on_rollback(connection: Any) -> None:
        writers.leave(connection.connection.dbapi_connection)

    @event.listens_for(engine, "checkin")
    def _on_checkin(dbapi_connection: Any, _record: Any) -> None:
        writers.leave(dbapi_connection)  # however a connection comes back, it holds no turn

    return engine


class WriterQueue:
    """One transaction at a time, handed over in arrival order (a FIFO lock that knows its holder,
    so a second ``leave`` by the same connection, or one by a connection without the turn, is a no-op)."""

    def __init__(self) -> None:
        self._mutex = threading.Lock()
        self._holder: object | None = None
        self._holder_thread: int | None = None
        self._held_since = 0.0
        self._waiting: deque[tuple[threading.Event, object, int]] = deque()

    def enter(self, owner: object, timeout: float) -> bool:
        """Wait for ``owner``'s turn; False after ``timeout`` s without one."""
        me = threading.get_ident()
        with self._mutex:
            if self._holder is None and not self._waiting:
                self._hand_to(owner, me)
                return True
            turn = threading.Event()
            self._waiting.append((turn, owner, me))
        if turn.wait(timeout):
            return True
        with self._mutex:
            if turn.is_set():
                return True  # handed over just as the wait ran out
            self._waiting.remove((turn, owner, me))
            return False

    def leave(self, owner: object) -> None:
        """End ``owner``'s turn, handing it to the first in line."""
        with self._mutex:
            if self._holder is not owner:
                return
            if self._waiting:
                turn, owner, thread = self._waiting.popleft()
                self._hand_to(owner, thread)
                turn.set()
            else:
                self._holder = self._holder_thread = None

    def _hand_to(self, owner: object, thread: int) -> None:
        self._holder, self._holder_thread, self._held_since = owner, thread, time.monotonic()

    def describe_holder(self) -> str:
        """Who holds the turn, for how long, and where its thread is now (what a timed-out waiter logs)."""
        with self._mutex:
            thread, since, waiting = self._holder_thread, self._held_since, len(self._waiting)
        if thread is None:
            return f"no holder now, {waiting} waiting"
        names = {t.ident: t.name for t in threading.enumerate()}
        frame = sys._current_frames().get(thread)
        where = "".join(_our_frames(traceback.extract_stack(frame))) if frame is not None else "(thread gone)\n"
        return f"held for {time.monotonic() - since:.1f} s by thread {names.get(thread, thread)}, {waiting} waiting; it is at:\n{where}"


def _our_frames(stack: traceback.StackSummary) -> list[str]:
    """The project's frames of ``stack`` and the innermost three: where our code waits, and on what."""
    ours = [f for f in stack[:-3] if "site-packages" not in f.filename and "/lib/python3" not in f.filename]
    return traceback.format_list([*ours, *stack[-3:]])


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions whose objects stay readable after commit, and that track whether their transaction wrote."""
    factory = sessionmaker(engine, expire_on_commit=False)

    @event.listens_for(factory, "after_flush")
    def _flushed(session: Session, _context: Any) -> None:
        session.info[WROTE] = True

    @event.listens_for(factory, "do_orm_execute")
    def _executed(state: ORMExecuteState) -> None:
        if state.is_insert or state.is_update or state.is_delete:
            state.session.info[WROTE] = True

    @event.listens_for(factory, "after_transaction_end")
    def _ended(session: Session, transaction: SessionTransaction) -> None:
        if transaction.parent is None:
            session.info.pop(WROTE, None)

    return factory
