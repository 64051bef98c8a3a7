"""The tables: fields, jobs (the durable queue), batches, blobs (policies, curves, grids), CMEMS snapshots, workers."""

from __future__ import annotations

from datetime import UTC, datetime
from enum import StrEnum
from typing import Any, ClassVar

from sqlalchemy import JSON, Boolean, CheckConstraint, DateTime, Enum, Float, ForeignKey, Index, Integer, LargeBinary, String, Text
from sqlalchemy.engine import Dialect
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator


def utcnow() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC on every backend (SQLite stores naive text, so we strip and re-attach)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        value = value.astimezone(UTC) if value.tzinfo else value.replace(tzinfo=UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Dialect) -> datetime | None:
        if value is None:
            return None
        return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


class JobStatus(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    CANCELLED = "cancelled"

    @property
    def is_terminal(self) -> bool:
        return self in (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


class Base(DeclarativeBase):
    type_annotation_map: ClassVar[dict[Any, Any]] = {dict[str, Any]: JSON, list[Any]: JSON, datetime: UTCDateTime}


class Blob(Base):
    """Bytes any process can load: a policy ``.npz``, a learning curve, a gridded field's data."""

    __tablename__ = "blobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))
    content_type: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(Integer)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class FieldRecord(Base):
    """A flow field: its validated JSON spec (and, for gridded sources, a data blob)."""

    __tablename__ = "fields"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    spec_hash: Mapped[str] = mapped_column(String(64), unique=True)
    name: Mapped[str] = mapped_column(String(200))
    source: Mapped[str] = mapped_column(String(32))
    spec: Mapped[dict[str, Any]]
    bounds: Mapped[dict[str, Any]]
    grid_shape: Mapped[list[Any]]
    v_fm: Mapped[float] = mapped_column(Float)
    geo: Mapped[dict[str, Any] | None]
    data_blob_id: Mapped[str | None] = mapped_column(ForeignKey("blobs.id"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class SnapshotRecord(Base):
    """A downloaded CMEMS snapshot, by the domain's cache key: a request with this key is never fetched again.

    The NetCDF bytes are a blob, so every API process and Ray node sees the snapshot without
    sharing the cache directory; the key's parts are kept as columns for operators.
    """

    __tablename__ = "cmems_snapshots"

    cache_key: Mapped[str] = mapped_column(String(32), primary_key=True)
    dataset_id: Mapped[str] = mapped_column(String(200))
    dataset_version: Mapped[str] = mapped_column(String(64))
    bbox: Mapped[list[Any]]
    time: Mapped[str] = mapped_column(String(32))
    depth: Mapped[str] = mapped_column(String(32))
    variables: Mapped[list[Any]]
    blob_id: Mapped[str] = mapped_column(ForeignKey("blobs.id"))
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class BatchRecord(Base):
    """Algorithms x rewards x seeds submitted together; its jobs point back here."""

    __tablename__ = "batches"

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    field_id: Mapped[str] = mapped_column(ForeignKey("fields.id"))
    spec: Mapped[dict[str, Any]]
    created_at: Mapped[datetime] = mapped_column(default=utcnow)


class JobRecord(Base):
    """One training run and its place in the durable queue.

    ``attempts`` counts claims; a worker's writes are fenced by ``(worker_id, attempts)`` so a
    worker that lost the job (its heartbeat went stale) cannot overwrite the retry.
    """

    __tablename__ = "jobs"
    __table_args__ = (
        Index("ix_jobs_queue", "status", "created_at"),
        Index("ix_jobs_field", "field_id"),
        Index("ix_jobs_batch", "batch_id"),
        Index("ix_jobs_batch_status", "batch_id", "status"),
        CheckConstraint("status IN (" + ", ".join(f"'{s.value}'" for s in JobStatus) + ")", name="ck_jobs_status"),
        CheckConstraint("attempts >= 0", name="ck_jobs_attempts"),
        CheckConstraint("episodes >= 1 AND episodes_done >= 0 AND env_steps >= 0", name="ck_jobs_episodes"),
        CheckConstraint("status <> 'running' OR worker_id IS NOT NULL", name="ck_jobs_running_has_worker"),
    )

    id: Mapped[str] = mapped_column(String(32), primary_key=True)
    field_id: Mapped[str] = mapped_column(ForeignKey("fields.id"))
    batch_id: Mapped[str | None] = mapped_column(ForeignKey("batches.id"))
    algorithm: Mapped[str] = mapped_column(String(32))
    reward: Mapped[str] = mapped_column(String(16))
    episodes: Mapped[int] = mapped_column(Integer)
    seed: Mapped[int] = mapped_column(Integer)
    goal: Mapped[list[Any]]
    obstacles: Mapped[list[Any]]
    vessel: Mapped[dict[str, Any]]
    hyperparameters: Mapped[dict[str, Any]]
    goal_radius: Mapped[float | None] = mapped_column(Float)
    max_steps: Mapped[int] = mapped_column(Integer)
    status: Mapped[JobStatus] = mapped_column(
        Enum(
            JobStatus, native_enum=False, create_constraint=False, validate_strings=True, length=16, values_callable=lambda e: [m.value for m in e]
        ),
        default=JobStatus.QUEUED,
    )
    """Stored as its value (a VARCHAR that ``ck_jobs_status`` keeps to ``JobStatus``, revision 0003; an unknown
    string is refused before it is sent); changes only along ``app.storage.queue.TRANSITIONS``."""
    cancel_requested: Mapped[bool] = mapped_column(Boolean, default=False)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    worker_id: Mapped[str | None] = mapped_column(String(64))
    heartbeat_at: Mapped[datetime | None]
    episodes_done: Mapped[int] = mapped_column(Integer, default=0)
    env_steps: Mapped[int] = mapped_column(Integer, default=0)
    smoothed_return: Mapped[float | None] = mapped_column(Float)
    progress_goal_rate: Mapped[float | None] = mapped_column(Float)
    episodes_per_second: Mapped[float | None] = mapped_column(Float)
    """Measured over the worker's last reports (``algorithms.progress``)."""
    eta_seconds: Mapped[float | None] = mapped_column(Float)
    """Seconds left at the recent step rate and episode length, as of the last report."""
    error: Mapped[str | None] = mapped_column(Text)
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]
    wall_seconds: Mapped[float | None] = mapped_column(Float)
    final_return: Mapped[float | None] = mapped_column(Float)
    goal_rate: Mapped[float | None] = mapped_column(Float)
    policy_blob_id: Mapped[str | None] = mapped_column(ForeignKey("blobs.id"))
    curve_blob_id: Mapped[str | None] = mapped_column(ForeignKey("blobs.id"))


class WorkerRecord(Base):
    """A live worker process; its heartbeat tells /readyz that jobs will be picked up."""

    __tablename__ = "workers"

    id: Mapped[str] = mapped_column(String(64), primary_key=True)
    host: Mapped[str] = mapped_column(String(200))
    pid: Mapped[int] = mapped_column(Integer)
    started_at: Mapped[datetime] = mapped_column(default=utcnow)
    heartbeat_at: Mapped[datetime] = mapped_column(default=utcnow)
