"""Blob rows: write once, read by id."""

from __future__ import annotations

import uuid

from sqlalchemy.orm import Session

from app.storage.models import Blob

OCTET_STREAM = "application/octet-stream"


def put_blob(session: Session, kind: str, data: bytes, content_type: str = OCTET_STREAM) -> str:
    """Store ``data`` and return the new blob's id (flushed, not committed)."""
    blob = Blob(id=uuid.uuid4().hex, kind=kind, content_type=content_type, size=len(data), data=data)
    session.add(blob)
    session.flush()
    return blob.id


def get_blob(session: Session, blob_id: str) -> bytes:
    blob = session.get(Blob, blob_id)
    assert blob is not None, f"dangling blob reference {blob_id}"
    return blob.data
