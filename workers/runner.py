"""The worker: a claim loop over the jobs table that runs each job as a Ray task.

One loop thread claims jobs while it has free slots, submits them to Ray, collects finished
tasks, forwards cancel requests to the progress board and writes progress to the job rows; a
heartbeat thread keeps the worker's and its jobs' heartbeats fresh, so any worker can tell a
dead one's jobs (stale heartbeat) and put them back in the queue.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import signal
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
from app.domain.errors import Cancelled, FlowRouteError, Interrupted
from app.services.training import TrainingOutcome, training_spec
from app.settings import Settings
from app.storage import checkpoints, queue
from app.storage.blobs import put_blob
from app.storage.models import JobRecord, JobStatus
from app.storage.unit_of_work import writing
from workers.tasks import ProgressBoard, train_remote

log = logging.getLogger("flowroute.worker")

LOCAL_RAY_OBJECT_STORE = 200 * 1024 * 1024
MAX_ERROR_CHARS = 300
RAY_STOP_SECONDS = 2.0
"""How long shutdown waits for Ray: a local Ray's processes to end, or a cluster to cancel our tasks."""
CANCEL_GRACE_SECONDS = 1.0
"""How long a cancelled task may take to hear its board before its process is stopped: a task that is still
compiling its kernels, or inside one long compiled call, reports nothing (a cancelled batch ran on 22-31 s)."""
RAY_RETRY_MAX_SECONDS = 60.0
"""The longest wait between two tries to start or reach Ray (1, 2, 4 ... s before it)."""
_ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
_PATH = re.compile(r"(?:/[\w.\-]+){2,}")


def _children() -> dict[int, list[int]]:
    """Parent pid -> child pids, from /proc."""
    tree: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        tree.setdefault(ppid, []).append(int(entry))
    return tree


def stop_descendants(timeout: float) -> None:
    """SIGTERM every descendant of this process (a local Ray's GCS, raylet and workers), SIGKILL
    what is left after ``timeout`` s, and reap our own children."""
    tree, pending, found = _children(), [os.getpid()], []
    while pending:
        kids = tree.get(pending.pop(), [])
        found += kids
        pending += kids
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in found:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, sig)
        deadline = time.monotonic() + (timeout if sig == signal.SIGTERM else 1.0)
        while time.monotonic() < deadline:
            with contextlib.suppress(ChildProcessError):
                while os.waitpid(-1, os.WNOHANG)[0] > 0:
                    pass
            if not any(os.path.exists(f"/proc/{pid}") and not _zombie(pid) for pid in found):
                return
            time.sleep(0.05)


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def short_error(exc: BaseException) -> str:
    """What a job's ``error`` says: the cause's type and first line, without Ray's traceback, ANSI
    colours, pids or server paths (the full traceback goes to the server log only)."""
    cause = getattr(exc, "cause", None) or exc  # a RayTaskError carries the task's own exception
    if isinstance(cause, FlowRouteError):
        text = str(cause)
    else:
        first = next((line for line in str(cause).splitlines() if line.strip()), "")
        text = f"{type(cause).__name__}: {first}" if first else type(cause).__name__
    text = _PATH.sub("<path>", _ANSI.sub("", text.splitlines()[0] if text else ""))
    text = re.sub(r"\bpid=\d+|\bip=[\d.]+", "", text).strip()
    return text[:MAX_ERROR_CHARS]


@dataclass
class Running:
    claim: queue.Claim
    ref: Any
    cancel_sent: bool = False
    cancel_sent_at: float = 0.0
    forced: bool = False
    """The task did not stop within ``CANCEL_GRACE_SECONDS`` of its cancel: its process was stopped."""


def ensure_ray(settings: Settings) -> bool:
    """Connect to ``RAY_ADDRESS`` or start a small local Ray; True if this call started it.

    ``address="local"``: without it Ray would join any cluster a ``ray start`` left on this machine.
    """
    if ray.is_initialized():
        return False
    common: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
    # ray.init on the main thread replaces the SIGTERM/SIGINT handlers with ones that raise
    # SystemExit anywhere in the loop: keep ours (they ask the worker to stop cleanly).
    main = threading.current_thread() is threading.main_thread()
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT)} if main else {}
    if settings.ray_address:
        ray.init(address=settings.ray_address, **common)
    else:
        ray.init(address="local", num_cpus=settings.ray_num_cpus, include_dashboard=False, object_store_memory=LOCAL_RAY_OBJECT_STORE, **common)
    for sig, handler in handlers.items():
        signal.signal(sig, handler)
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
        self._ray_starting = False
        self._ray_since = 0.0
        self._ray_error: str | None = None
        self._ray_failures = 0
        self._ray_retry_at = 0.0
        self._listed = True
        self._taking: tuple[Any, Any] | None = None
        """The board's pending answers (progress, checkpoints) of the last ``_push_progress``."""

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
        """Give running jobs back to the queue first (the attempt is not counted), then stop their
        tasks and the local Ray, never waiting on Ray for long: on Ctrl-C or a group SIGTERM its
        processes got the signal too and may already be gone."""
        with self._lock:
            running = list(self.running.values())
            self.running.clear()
        if self._board is not None:  # keep the checkpoints that arrived since the last progress push
            try:
                self._store_checkpoints({r.claim[0]: r for r in running})
            except Exception:  # never let them stop the jobs' release
                log.exception("worker %s: could not store the last checkpoints", self.id)
        with writing(self.sessions) as session:
            for r in running:
                queue.release(session, self.id, r.claim)
            queue.forget_worker(session, self.id)
        log.info("worker %s: released %d job(s) on shutdown", self.id, len(running))

        if self._started_ray:
            # Our local Ray: end its processes ourselves. ``ray.shutdown`` can hold the GIL for
            # many seconds talking to processes the same group signal already stopped.
            stop_descendants(RAY_STOP_SECONDS)
            return

        def cancel_tasks() -> None:  # on a cluster, stop our tasks there
            for r in running:
                try:
                    ray.cancel(r.ref, force=True)
                except Exception:
                    log.debug("worker %s: cancel failed on shutdown", self.id, exc_info=True)

        stopper = threading.Thread(target=cancel_tasks, name="flowroute-ray-cancel", daemon=True)
        stopper.start()
        stopper.join(RAY_STOP_SECONDS)

    # -- heartbeat -------------------------------------------------------------------------

    def _beat_once(self) -> None:
        with self._lock:
            claims = [r.claim for r in self.running.values()]
        problem = self.ray_problem()
        with writing(self.sessions) as session:
            if problem is None:
                lost = queue.heartbeat(session, self.id, claims)
            else:  # not a worker that will pick jobs up: off the live list, and the queue says why
                lost = set()
                queue.note_waiting(session, self.id, problem)
            queue.requeue_stale(session, self.settings.stale_seconds, self.settings.max_attempts)
            queue.forget_dead_workers(session, self.settings.stale_seconds)
        if problem is not None and self._listed:
            log.error("worker %s: not ready: %s", self.id, problem)
        self._listed = problem is None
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
                if time.monotonic() < self._ray_retry_at:
                    return
                self._start_ray()
                if not self.ray_ready.is_set():
                    return
            with writing(self.sessions) as session:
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
        """Start (or reach) Ray; on failure retry after a backoff (1, 2, 4 ... 60 s). ``ray.init`` can hang for
        minutes (an address where nothing listens, raylet agents that time out): the heartbeat thread reports
        that meanwhile (``ray_problem``). It runs on the loop thread: Ray's calls hang from a thread other
        than the one that started it once that one has ended."""
        self._ray_since = time.monotonic()
        self._ray_starting = True
        try:
            self._started_ray = ensure_ray(self.settings)
            self._gpu = ray_has_gpu()
            self._board = ProgressBoard.remote()  # type: ignore[attr-defined]
        except Exception as exc:
            self._ray_starting = False
            self._ray_failures += 1
            self._ray_error = short_error(exc)
            self._ray_retry_at = time.monotonic() + min(RAY_RETRY_MAX_SECONDS, 2.0 ** (self._ray_failures - 1))
            log.error("worker %s: Ray did not start (try %d): %s", self.id, self._ray_failures, self._ray_error, exc_info=exc)
            with contextlib.suppress(Exception):
                ray.shutdown()  # what a failed start left behind
            return
        self._ray_starting = False
        self._ray_error = None
        self._ray_failures = 0
        self.ray_ready.set()
        log.info("worker %s: Ray is ready", self.id)

    def ray_problem(self) -> str | None:
        """Why this worker cannot run jobs now (None while it can, or has not needed Ray yet): Ray failed to
        start, or has been starting for over ``ray_start_seconds``."""
        if self.ray_ready.is_set():
            return None
        where = f"Ray at {self.settings.ray_address}" if self.settings.ray_address else "the local Ray"
        starting = self._ray_starting
        if starting and time.monotonic() - self._ray_since > self.settings.ray_start_seconds:
            last = f"; the last try failed: {self._ray_error}" if self._ray_error else ""
            return f"{where} has not started after {time.monotonic() - self._ray_since:.0f} s{last}"
        if not starting and self._ray_error is not None:
            wait = max(0.0, self._ray_retry_at - time.monotonic())
            return f"{where} failed to start ({self._ray_failures} tries): {self._ray_error}; next try in {wait:.0f} s"
        return None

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
            self._mark(claim, JobStatus.CANCELLED, error=short_error(exc))
        except TaskCancelledError:
            if run.forced:  # a cancel it did not hear in time
                self._mark(claim, JobStatus.CANCELLED, error="cancelled (its task was stopped)")
            return  # else we cancelled it: the job was lost or we are shutting down
        except Interrupted as exc:  # its process got SIGTERM after saving a checkpoint: the retry resumes
            self._retry_or_fail(claim, str(exc))
        except FlowRouteError as exc:
            log.info("worker %s: job %s refused its input: %s", self.id, claim[0], short_error(exc))
            self._mark(claim, JobStatus.FAILED, error=short_error(exc))
        except RayError as exc:
            if run.forced:  # its process was stopped on a cancel
                self._mark(claim, JobStatus.CANCELLED, error="cancelled (its task was stopped)")
                return
            log.error("worker %s: job %s: Ray error", self.id, claim[0], exc_info=exc)
            self._retry_or_fail(claim, short_error(exc))
        except Exception as exc:
            log.error("worker %s: job %s failed", self.id, claim[0], exc_info=exc)
            self._mark(claim, JobStatus.FAILED, error=short_error(exc))
        else:
            with writing(self.sessions) as session:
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
                else:
                    checkpoints.drop(session, claim[0])

    def _mark(self, claim: queue.Claim, status: JobStatus, **values: Any) -> None:
        with writing(self.sessions) as session:
            queue.finish(session, self.id, claim, status, **values)

    def _retry_or_fail(self, claim: queue.Claim, reason: str) -> None:
        if claim[1] >= self.settings.max_attempts:
            self._mark(claim, JobStatus.FAILED, error=f"{reason} (attempt {claim[1]} of {self.settings.max_attempts})")
            return
        with writing(self.sessions) as session:
            queue.requeue(session, self.id, claim, reason)

    def _drop_lost(self) -> None:
        with self._lock:
            lost, self.lost = self.lost, set()
            dropped = [self.running.pop(j) for j in lost if j in self.running]
        for run in dropped:
            log.warning("worker %s: lost job %s (heartbeat went stale); stopping its task", self.id, run.claim[0])
            ray.cancel(run.ref, force=True)

    def _push_progress(self) -> None:
        """Write the progress and checkpoints the board holds, without waiting for it: a board that is still
        starting (its actor's process, seconds on a loaded host) held the loop, and the cancels behind it, for 10-30 s."""
        if not self.running or self._board is None:
            return
        if self._taking is None:
            self._taking = (self._board.take.remote(), self._board.take_checkpoints.remote())
        ready, _ = ray.wait(list(self._taking), num_returns=2, timeout=0)
        if len(ready) < 2:
            return  # asked; the answers are read on a later turn of the loop
        snapshot, taken = ray.get(list(self._taking))
        self._taking = None
        with writing(self.sessions) as session:
            for job_id, progress in snapshot.items():
                run = self.running.get(job_id)
                if run is not None:
                    queue.record_progress(session, self.id, run.claim, progress)
        self._store_checkpoints(dict(self.running), taken)

    def _store_checkpoints(self, running: dict[str, Running], taken: dict[str, bytes] | None = None) -> None:
        """Write the DQN checkpoints the board holds (``taken``, or asked for now), fenced like progress (a lost job's are dropped)."""
        if taken is None:
            taken = ray.get(self._board.take_checkpoints.remote())
            if self._taking is not None:  # a take still pending holds the older ones
                taken = {**ray.get(self._taking[1]), **taken}
        for job_id, data in taken.items():
            run = running.get(job_id)
            if run is None:
                continue
            with writing(self.sessions) as session:
                if job_id not in queue.heartbeat(session, self.id, [run.claim]):
                    checkpoints.save(session, job_id, data)

    def _forward_cancels(self) -> None:
        """Tell the board which jobs to stop; stop the process of one that has not within ``CANCEL_GRACE_SECONDS``."""
        now = time.monotonic()
        for job_id, run in list(self.running.items()):
            if run.cancel_sent and not run.forced and now - run.cancel_sent_at >= CANCEL_GRACE_SECONDS:
                run.forced = True
                log.info("worker %s: job %s did not stop within %g s of its cancel; stopping its task", self.id, job_id, CANCEL_GRACE_SECONDS)
                ray.cancel(run.ref, force=True)
        pending = [job_id for job_id, r in self.running.items() if not r.cancel_sent]
        if not pending:
            return
        with self.sessions() as session:
            wanted = queue.cancel_requested(session, pending)
        for job_id in wanted:
            self.running[job_id].cancel_sent = True
            self.running[job_id].cancel_sent_at = now
            self._board.cancel.remote(job_id)
