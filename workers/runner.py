"""The worker: a claim loop over the jobs table that runs each job as a Ray task.

One loop thread claims jobs while it has free slots, submits them to Ray, collects finished
tasks, forwards cancel requests to the progress board and writes progress to the job rows; a
heartbeat thread keeps the worker's and its jobs' heartbeats fresh, so any worker can tell a
dead one's jobs (stale heartbeat) and put them back in the queue.
"""

from __future__ import annotations

import logging
import os
import socket
import threading
import time
import uuid
from dataclasses import dataclass
from typing import Any

import ray
from ray.exceptions import RayError, TaskCancelledError
from sqlalchemy.orm import Session, sessionmaker

from app.domain.algorithms.training import Algorithm
from app.domain.errors import Cancelled, FlowRouteError
from app.services.training import TrainingOutcome, training_spec
from app.settings import Settings
from app.storage import queue
from app.storage.blobs import put_blob
from app.storage.models import JobRecord, JobStatus
from workers.tasks import ProgressBoard, train_remote

log = logging.getLogger("flowroute.worker")

LOCAL_RAY_OBJECT_STORE = 200 * 1024 * 1024


@dataclass
class Running:
    claim: queue.Claim
    ref: Any
    cancel_sent: bool = False


def ensure_ray(settings: Settings) -> bool:
    """Connect to ``RAY_ADDRESS`` or start a small local Ray; True if this call started it.

    ``address="local"``: without it Ray would join any cluster a ``ray start`` left on this machine.
    """
    if ray.is_initialized():
        return False
    common: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
    if settings.ray_address:
        ray.init(address=settings.ray_address, **common)
    else:
        ray.init(address="local", num_cpus=settings.ray_num_cpus, include_dashboard=False, object_store_memory=LOCAL_RAY_OBJECT_STORE, **common)
    return True


def ray_has_gpu() -> bool:
    return bool(ray.cluster_resources().get("GPU", 0) >= 1)


class Worker:
    """Runs up to ``settings.worker_slots`` jobs at once; ``run(stop)`` until ``stop`` is set."""

    def __init__(self, settings: Settings, sessions: sessionmaker[Session], worker_id: str | None = None) -> None:
        self.settings = settings
        self.sessions = sessions
        self.id = worker_id or f"{socket.gethostname()}-{uuid.uuid4().hex[:8]}-{os.getpid()}"
        self.running: dict[str, Running] = {}
        self.lost: set[str] = set()
        self._lock = threading.Lock()
        self._board: Any = None
        self._gpu = False
        self._started_ray = False
        self.ray_ready = threading.Event()

    # -- lifecycle -------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> None:
        beat_stop = threading.Event()
        beat = threading.Thread(target=self._heartbeat_loop, args=(beat_stop,), name="flowroute-heartbeat", daemon=True)
        self._beat_once()
        beat.start()
        next_progress = 0.0
        try:
            while not stop.is_set():
                try:
                    now = time.monotonic()
                    self._collect()
                    self._drop_lost()
                    if now >= next_progress:
                        self._push_progress()
                        next_progress = now + self.settings.progress_seconds
                    self._forward_cancels()
                    self._claim_more(stop)
                except Exception:  # keep the loop alive through a transient DB or Ray error
                    log.exception("worker %s: loop error", self.id)
                stop.wait(self.settings.poll_seconds)
        finally:
            beat_stop.set()
            beat.join(timeout=5)
            self._shutdown()

    def _shutdown(self) -> None:
        """Stop running tasks and give their jobs back to the queue (the attempt is not counted)."""
        with self._lock:
            running = list(self.running.values())
            self.running.clear()
        for r in running:
            ray.cancel(r.ref, force=True)
        with self.sessions.begin() as session:
            for r in running:
                queue.release(session, self.id, r.claim)
            queue.forget_worker(session, self.id)
        if self._started_ray:
            ray.shutdown()

    # -- heartbeat -------------------------------------------------------------------------

    def _beat_once(self) -> None:
        with self._lock:
            claims = [r.claim for r in self.running.values()]
        with self.sessions.begin() as session:
            lost = queue.heartbeat(session, self.id, claims)
            queue.requeue_stale(session, self.settings.stale_seconds, self.settings.max_attempts)
        if lost:
            with self._lock:
                self.lost |= lost

    def _heartbeat_loop(self, stop: threading.Event) -> None:
        while not stop.wait(self.settings.heartbeat_seconds):
            try:
                self._beat_once()
            except Exception:
                log.exception("worker %s: heartbeat failed", self.id)

    # -- claiming and running --------------------------------------------------------------

    def _claim_more(self, stop: threading.Event) -> None:
        while len(self.running) < self.settings.worker_slots and not stop.is_set():
            if not self.ray_ready.is_set():
                with self.sessions() as session:
                    if not queue.has_queued(session):
                        return
                self._start_ray()
            with self.sessions.begin() as session:
                claim = queue.claim(session, self.id)
                if claim is None:
                    return
                job = session.get(JobRecord, claim[0])
                assert job is not None
                spec = training_spec(session, job)
                algorithm = Algorithm(job.algorithm)
            use_gpu = self._gpu and not algorithm.is_tabular
            options: dict[str, Any] = {"num_gpus": 1, "num_cpus": 1} if use_gpu else {"num_cpus": 1}
            ref = train_remote.options(**options).remote(spec, self._board, "cuda" if use_gpu else "cpu")
            with self._lock:
                self.running[claim[0]] = Running(claim, ref)
            log.info("worker %s: started job %s (attempt %d)", self.id, claim[0], claim[1])

    def _start_ray(self) -> None:
        self._started_ray = ensure_ray(self.settings)
        self._gpu = ray_has_gpu()
        self._board = ProgressBoard.remote()  # type: ignore[attr-defined]
        self.ray_ready.set()

    def _collect(self) -> None:
        if not self.running:
            return
        refs = {r.ref: job_id for job_id, r in self.running.items()}
        ready, _ = ray.wait(list(refs), num_returns=len(refs), timeout=0)
        for ref in ready:
            job_id = refs[ref]
            with self._lock:
                run = self.running.pop(job_id)
            self._finish(run, ref)
            self._board.forget.remote(job_id)

    def _finish(self, run: Running, ref: Any) -> None:
        claim = run.claim
        try:
            outcome: TrainingOutcome = ray.get(ref)
        except Cancelled as exc:
            self._mark(claim, JobStatus.CANCELLED, error=str(exc))
        except TaskCancelledError:
            return  # we cancelled it: the job was lost or we are shutting down
        except FlowRouteError as exc:
            self._mark(claim, JobStatus.FAILED, error=str(exc))
        except RayError as exc:
            self._retry_or_fail(claim, f"{type(exc).__name__}: {exc}")
        except Exception as exc:
            self._mark(claim, JobStatus.FAILED, error=f"{type(exc).__name__}: {exc}")
        else:
            with self.sessions.begin() as session:
                stored = queue.finish(
                    session,
                    self.id,
                    claim,
                    JobStatus.SUCCEEDED,
                    policy_blob_id=put_blob(session, "policy", outcome.policy),
                    curve_blob_id=put_blob(session, "curve", outcome.curve),
                    final_return=outcome.final_return,
                    goal_rate=outcome.goal_rate,
                    wall_seconds=outcome.wall_seconds,
                    env_steps=outcome.env_steps,
                    episodes_done=outcome.episodes_done,
                    smoothed_return=outcome.smoothed_return,
                    progress_goal_rate=outcome.recent_goal_rate,
                )
                if not stored:
                    session.rollback()  # the job was taken away meanwhile: drop the blobs too

    def _mark(self, claim: queue.Claim, status: JobStatus, **values: Any) -> None:
        with self.sessions.begin() as session:
            queue.finish(session, self.id, claim, status, **values)

    def _retry_or_fail(self, claim: queue.Claim, reason: str) -> None:
        if claim[1] >= self.settings.max_attempts:
            self._mark(claim, JobStatus.FAILED, error=f"{reason} (attempt {claim[1]} of {self.settings.max_attempts})")
            return
        with self.sessions.begin() as session:
            queue.requeue(session, self.id, claim, reason)

    def _drop_lost(self) -> None:
        with self._lock:
            lost, self.lost = self.lost, set()
            dropped = [self.running.pop(j) for j in lost if j in self.running]
        for run in dropped:
            log.warning("worker %s: lost job %s (heartbeat went stale); stopping its task", self.id, run.claim[0])
            ray.cancel(run.ref, force=True)

    def _push_progress(self) -> None:
        if not self.running or self._board is None:
            return
        snapshot: dict[str, dict[str, Any]] = ray.get(self._board.take.remote())
        with self.sessions.begin() as session:
            for job_id, progress in snapshot.items():
                run = self.running.get(job_id)
                if run is not None:
                    queue.record_progress(session, self.id, run.claim, progress)

    def _forward_cancels(self) -> None:
        pending = [job_id for job_id, r in self.running.items() if not r.cancel_sent]
        if not pending:
            return
        with self.sessions() as session:
            wanted = queue.cancel_requested(session, pending)
        for job_id in wanted:
            self.running[job_id].cancel_sent = True
            self._board.cancel.remote(job_id)
