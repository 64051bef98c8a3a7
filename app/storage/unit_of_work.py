"""The unit of work: the one place where a service's transactions end (SQLite's single-writer rule).

On SQLite every transaction, a read too, holds the process's write turn (app/storage/db.py), so
no transaction may stay open across slow work (an import, a download, rasterising a world, a
wait), and writes are short. Services say what they do, and this module ends the transaction:

- ``with read(session):`` queries; the transaction ends when the block leaves (committed, so
  the loaded objects stay readable). A read that wrote is refused (``PendingWrites``, rolled back).
- ``with write(session):`` one use case's writes, computed before the block; committed when the
  block leaves, rolled back if it raises.
- ``compute(session)`` before slow work: a read still open (a query outside any block) is ended
  here; slow work inside a ``read`` or ``write`` block is refused (``HeldTransaction``).
- ``with writing(sessions) as session:`` a fresh session's one write block (the worker's steps).
- ``end_transaction`` ends what a request left open, in the endpoint's own call (``SessionRoute``,
  app/api/deps.py).

Blocks nest: only the outermost one ends the transaction, so a job and its inline field (the
field's ``write`` inside the job's) are committed together, or neither is. PostgreSQL gets the
same short transactions: nothing here depends on the backend.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal

from sqlalchemy import exc as sa_exc
from sqlalchemy.orm import Session, sessionmaker

from app.storage.db import WROTE

Scope = Literal["read", "write"]
SCOPES = "flowroute_scopes"
"""``session.info`` key: the open blocks, outermost first."""


def has_written(session: Session) -> bool:
    """The open transaction has (or will flush) writes."""
    return bool(session.new or session.dirty or session.deleted or session.info.get(WROTE))


class PendingWrites(RuntimeError):
    """A read block (or the read ``compute`` ends) whose transaction has written: writes go in ``write``."""


class HeldTransaction(RuntimeError):
    """Slow work asked for inside a read or write block, which would hold the transaction across it."""


def _end(session: Session, scope: Scope) -> None:
    if not session.in_transaction():
        return
    if scope == "read" and has_written(session):
        session.rollback()
        raise PendingWrites("a read wrote (rolled back): compute first, then write in one `write` block")
    try:
        session.commit()
    except BaseException:
        session.rollback()  # a flush that failed on commit: the session stays usable
        raise


@contextmanager
def _block(session: Session, scope: Scope) -> Iterator[Session]:
    scopes: list[Scope] = session.info.setdefault(SCOPES, [])
    if scope == "write" and "read" in scopes:
        raise PendingWrites("a write block inside a read block: end the read, compute, then write")
    scopes.append(scope)
    try:
        yield session
    except BaseException:
        scopes.pop()
        if not scopes and session.in_transaction():
            session.rollback()
        raise
    scopes.pop()
    if not scopes:
        _end(session, scope)


@contextmanager
def read(session: Session) -> Iterator[Session]:
    """Queries whose transaction ends when the block leaves; refused (rolled back) if it wrote."""
    with _block(session, "read"):
        yield session


@contextmanager
def write(session: Session) -> Iterator[Session]:
    """One use case's writes in one short transaction: committed when the outermost block leaves,
    rolled back if it raises. Compute what is slow before entering."""
    with _block(session, "write"):
        yield session


@contextmanager
def writing(sessions: sessionmaker[Session]) -> Iterator[Session]:
    """A fresh session's one write block (a worker's step), which the services it calls join."""
    with sessions() as session, write(session):
        yield session


def compute(session: Session) -> None:
    """Before slow work: end a read still open (refused if it wrote); refused inside a block."""
    if session.info.get(SCOPES):
        raise HeldTransaction(f"slow work inside a {session.info[SCOPES][0]} block would hold its transaction")
    _end(session, "read")


def end_transaction(session: Session, failed: bool) -> None:
    """End whatever transaction ``session`` still has open, as closing it would, but now: after a
    failure, or with writes its owner did not commit, roll back; a read is committed, so the objects
    it loaded stay readable."""
    if not session.in_transaction():
        return
    if failed or has_written(session):
        session.rollback()
        return
    try:
        session.commit()
    except sa_exc.SQLAlchemyError:  # a read on a connection that broke (the route answered already): nothing to keep
        session.rollback()
