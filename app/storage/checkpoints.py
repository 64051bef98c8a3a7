"""A training job's latest checkpoint: one blob row per job, replaced in place.

The blob's id is derived from the job's id, so any worker that claims a retried job finds it
without a column or a migration; ``drop`` removes it once the job has its policy.
"""

from __future__ import annotations

import uuid

from sqlalchemy import delete
from sqlalchemy.orm import Session

from app.storage.blobs import OCTET_STREAM
from app.storage.models import Blob

_NAMESPACE = uuid.UUID("6f1d3c52-6a0e-4c1b-9a53-1f0d6a2b7c13")


def checkpoint_blob_id(job_id: str) -> str:
    return uuid.uuid5(_NAMESPACE, job_id).hex


def load(session: Session, job_id: str) -> bytes | None:
    blob = session.get(Blob, checkpoint_blob_id(job_id))
    return None if blob is None else blob.data


def save(session: Session, job_id: str, data: bytes) -> None:
    """Replace the job's checkpoint (flushed, not committed)."""
    blob_id = checkpoint_blob_id(job_id)
    blob = session.get(Blob, blob_id)
    if blob is None:
        session.add(Blob(id=blob_id, kind="checkpoint", content_type=OCTET_STREAM, size=len(data), data=data))
    else:
        blob.data, blob.size = data, len(data)
    session.flush()


def drop(session: Session, job_id: str) -> None:
    session.execute(delete(Blob).where(Blob.id == checkpoint_blob_id(job_id)))
