"""What runs on Ray: the training task and the progress board it reports to.

The task never touches the database (a Ray node may not reach it, and SQLite is one file):
it reports progress to a ``ProgressBoard`` actor owned by its worker and learns from the
board's answer whether to go on. If the worker dies, its board dies with it, the task's next
report fails, and the orphaned training stops by itself.
"""

from __future__ import annotations

import time
from dataclasses import asdict
from typing import Any

import ray

from app.domain.algorithms.progress import Progress
from app.services.training import TrainingOutcome, TrainingSpec, execute


@ray.remote(num_cpus=0, max_concurrency=16)  # type: ignore[call-overload]
class ProgressBoard:
    """Latest progress per running job, and the set of jobs asked to stop."""

    def __init__(self) -> None:
        self.latest: dict[str, dict[str, Any]] = {}
        self.stop: set[str] = set()
        self.checkpoints: dict[str, bytes] = {}

    def report(self, job_id: str, progress: dict[str, Any]) -> bool:
        self.latest[job_id] = progress
        return job_id not in self.stop

    def checkpoint(self, job_id: str, data: bytes) -> None:
        """Keep a job's latest checkpoint until the worker stores it in the database."""
        self.checkpoints[job_id] = data

    def take_checkpoints(self) -> dict[str, bytes]:
        taken, self.checkpoints = self.checkpoints, {}
        return taken

    def cancel(self, job_id: str) -> None:
        self.stop.add(job_id)

    def take(self) -> dict[str, dict[str, Any]]:
        """The snapshots reported since the last call."""
        latest, self.latest = self.latest, {}
        return latest

    def forget(self, job_id: str) -> None:
        self.stop.discard(job_id)
        self.latest.pop(job_id, None)
        self.checkpoints.pop(job_id, None)


REPORT_EVERY_S = 0.25


def train_job(spec: TrainingSpec, board: Any, device: str) -> TrainingOutcome:
    """Train one job, reporting to ``board`` at most every 0.25 s (and at the end)."""
    last = 0.0

    def callback(progress: Progress) -> bool:
        nonlocal last
        now = time.monotonic()
        if now - last < REPORT_EVERY_S and progress.episodes_done < progress.episodes_total:
            return True
        last = now
        return bool(ray.get(board.report.remote(spec.job_id, asdict(progress))))

    def send_checkpoint(data: bytes) -> None:
        ray.get(board.checkpoint.remote(spec.job_id, data))

    return execute(spec, callback, device, send_checkpoint)


train_remote = ray.remote(max_retries=0)(train_job)
