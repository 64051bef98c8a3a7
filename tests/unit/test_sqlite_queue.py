"""SQLite transactions of one process take their turns in arrival order (app/storage/db.py).

SQLite's own busy handler lets the latest arrival win (it polls every 1-2 ms while an early
waiter sleeps 100 ms between tries), which starved a burst of submissions past the busy timeout."""

from __future__ import annotations

import threading
import time
from collections import Counter
from pathlib import Path

import pytest
from sqlalchemy import Engine, text
from sqlalchemy.exc import IntegrityError

from app.storage.db import WriterQueue, make_engine, make_session_factory


@pytest.fixture
def engine(tmp_path: Path) -> Engine:
    engine = make_engine(f"sqlite:///{tmp_path / 'queue.db'}")
    with engine.begin() as connection:
        connection.execute(text("CREATE TABLE turns (waiter INTEGER UNIQUE, thread INTEGER, turn INTEGER)"))
    return engine


def test_busy_writers_take_turns(engine: Engine) -> None:
    """Sixteen threads writing as fast as they can: in the first half of all the transactions every
    thread has had about its share (SQLite's polling alone leaves some with almost none)."""
    sessions = make_session_factory(engine)
    threads, turns = 16, 20

    def write(thread: int) -> None:
        for turn in range(turns):
            with sessions.begin() as session:
                session.execute(text("INSERT INTO turns (thread, turn) VALUES (:t, :n)"), {"t": thread, "n": turn})

    workers = [threading.Thread(target=write, args=(t,)) for t in range(threads)]
    for worker in workers:
        worker.start()
    for worker in workers:
        worker.join(timeout=60)
    with engine.connect() as connection:
        order = [row[0] for row in connection.execute(text("SELECT thread FROM turns ORDER BY rowid"))]
    assert len(order) == threads * turns
    first_half = Counter(order[: len(order) // 2])
    assert min(first_half.get(t, 0) for t in range(threads)) >= turns // 2 - 3, first_half


def test_a_failed_or_abandoned_transaction_gives_up_its_turn(engine: Engine) -> None:
    sessions = make_session_factory(engine)
    with sessions() as session:
        session.execute(text("INSERT INTO turns (waiter) VALUES (1)"))
        with pytest.raises(IntegrityError):
            session.execute(text("INSERT INTO turns (waiter) VALUES (1)"))
        session.rollback()
    abandoned = sessions()
    abandoned.execute(text("INSERT INTO turns (waiter) VALUES (2)"))
    abandoned.close()  # neither commit nor rollback by hand
    started = time.monotonic()
    with sessions.begin() as session:
        session.execute(text("INSERT INTO turns (waiter) VALUES (3)"))
    assert time.monotonic() - started < 5.0  # a leaked turn would hold this for the whole 30 s timeout
    with engine.connect() as connection:
        assert [row[0] for row in connection.execute(text("SELECT waiter FROM turns ORDER BY waiter"))] == [3]


def test_a_waiter_that_times_out_can_name_the_holder_and_where_it_is() -> None:
    queue = WriterQueue()
    holding, release = threading.Event(), threading.Event()

    def hold_the_turn_while_sleeping() -> None:
        assert queue.enter("slow", 1.0)
        holding.set()
        release.wait(10)
        queue.leave("slow")

    holder = threading.Thread(target=hold_the_turn_while_sleeping, name="slow-writer")
    holder.start()
    assert holding.wait(5)
    assert not queue.enter("late", 0.2)
    described = queue.describe_holder()
    release.set()
    holder.join(5)
    assert described.startswith("held for ") and "by thread slow-writer, 0 waiting" in described, described
    assert "hold_the_turn_while_sleeping" in described and "release.wait(10)" in described, described
    assert queue.enter("late", 1.0)  # the timed-out waiter left the line: the turn is free again
    assert queue.describe_holder().startswith("held for ")
