"""job lifecycle: CHECK constraints on the jobs' status (the JobStatus enum) and counters

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-16
"""

from collections.abc import Sequence

from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
CHECKS = {
    "ck_jobs_status": "status IN (" + ", ".join(f"'{s}'" for s in STATUSES) + ")",
    "ck_jobs_attempts": "attempts >= 0",
    "ck_jobs_episodes": "episodes >= 1 AND episodes_done >= 0 AND env_steps >= 0",
    "ck_jobs_running_has_worker": "status <> 'running' OR worker_id IS NOT NULL",
}


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:  # SQLite: the table is copied with the constraints
        for name, condition in CHECKS.items():
            batch.create_check_constraint(name, condition)
        batch.create_index("ix_jobs_batch_status", ["batch_id", "status"])


def downgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.drop_index("ix_jobs_batch_status")
        for name in CHECKS:
            batch.drop_constraint(name, type_="check")
