"""A cluster on one machine, from real parts only: a private PostgreSQL instance (its own data
directory and port, so a test may stop it without touching anyone else's database), a real
``ray start --head`` (own port, own temp dir, stopped with its own process group: ``ray stop``
would stop every Ray on the machine), ``flowroute serve`` without its embedded worker, and
``flowroute worker`` processes attached to the head through ``RAY_ADDRESS``.
"""

from __future__ import annotations

import contextlib
import glob
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.conftest import FAST, Process, Server, descendants, free_port

RAY = str(Path(sys.executable).with_name("ray"))
GOAL = [110, 90]


def _postgres_bin() -> Path | None:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    return Path(found[-1]).parent if found else None


class PrivatePostgres:
    """A throw-away PostgreSQL cluster on 127.0.0.1 (trust auth), run as the ``postgres`` user when we are root."""

    def __init__(self) -> None:
        bindir = _postgres_bin()
        if bindir is None:
            pytest.skip("no PostgreSQL server binaries (/usr/lib/postgresql/*/bin)")
        self.bindir = bindir
        self.root = Path(tempfile.mkdtemp(prefix="frpg-"))
        self.data = self.root / "data"
        self.port = free_port()
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres", "postgres")
        self._run("initdb", "-D", str(self.data), "-A", "trust", "-U", "postgres", "--no-sync", "-E", "UTF8")
        self.start()

    def _run(self, tool: str, *args: str) -> None:
        command = [str(self.bindir / tool), *args]
        if os.geteuid() == 0:
            command = ["runuser", "-u", "postgres", "--", *command]
        done = subprocess.run(command, capture_output=True, text=True, timeout=60)
        if done.returncode != 0:
            raise RuntimeError(f"{tool} failed: {done.stdout[-1500:]} {done.stderr[-1500:]}")

    def start(self) -> None:
        options = f"-p {self.port} -k {self.root} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200"
        self._run("pg_ctl", "-D", str(self.data), "-o", options, "-l", str(self.root / "server.log"), "-w", "-t", "60", "start")

    def stop(self) -> None:
        """A fast shutdown: open connections are cut, as in a failover or a restart."""
        self._run("pg_ctl", "-D", str(self.data), "-m", "fast", "-w", "-t", "60", "stop")

    def create_database(self) -> str:
        """A fresh database; its SQLAlchemy URL."""
        import psycopg

        name = f"flowroute_prod_{uuid.uuid4().hex[:8]}"
        with psycopg.connect(f"postgresql://postgres@127.0.0.1:{self.port}/postgres", autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return f"postgresql+psycopg://postgres@127.0.0.1:{self.port}/{name}"

    def destroy(self) -> None:
        with contextlib.suppress(RuntimeError):  # already stopped
            self.stop()
        shutil.rmtree(self.root, ignore_errors=True)


@pytest.fixture(scope="session")
def postgres() -> Iterator[PrivatePostgres]:
    server = PrivatePostgres()
    yield server
    server.destroy()


class RayHead:
    """``ray start --head --block`` in its own session; ``pid`` is the root of every process of this cluster."""

    def __init__(self) -> None:
        self.port = free_port()
        self.temp_dir = Path(tempfile.mkdtemp(prefix="frray-"))  # short: Ray's socket paths must fit 107 bytes
        self.log = self.temp_dir / "head.log"
        with self.log.open("wb") as out:
            self.proc = subprocess.Popen(
                [RAY, "start", "--head", "--block", f"--port={self.port}", "--num-cpus=2", "--include-dashboard=false",
                 f"--temp-dir={self.temp_dir}", "--object-store-memory=100000000", "--disable-usage-stats"],
                stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                env={**os.environ, "RAY_DISABLE_FAILURE_SIGNAL_HANDLER": "1"},
            )  # fmt: skip
        deadline = time.monotonic() + 120
        while "Ray runtime started" not in self.log.read_text():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"ray head failed: {self.log.read_text()[-2000:]}")
            time.sleep(0.3)
        self.address = f"127.0.0.1:{self.port}"

    def task_processes(self, name: str) -> list[int]:
        """Pids of this cluster's Ray worker processes now executing task ``name`` (``ray::name``)."""
        found = []
        for pid in descendants(self.proc.pid):
            try:
                title = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
            except OSError:
                continue
            if title.startswith(f"ray::{name}"):
                found.append(pid)
        return found

    def stop(self) -> None:
        """Killed at once: nothing of it is kept, and a graceful stop (SIGTERM) took over 10 s on 2 cores."""
        pids = descendants(self.proc.pid)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.proc.pid, signal.SIGKILL)
        for pid in pids:  # anything of ours that left the process group
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(10)
        shutil.rmtree(self.temp_dir, ignore_errors=True)


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[RayHead]:
    head = RayHead()
    yield head
    head.stop()


class Cluster:
    """API + workers of one test on one database; everything is stopped by ``close``."""

    def __init__(self, url: str, ray: RayHead, tmp: Path, **env: str) -> None:
        self.tmp = tmp
        self.env = {
            **FAST,
            "DATABASE_URL": url,
            "RAY_ADDRESS": ray.address,
            "FLOWROUTE_EMBEDDED_WORKER": "false",
            "FLOWROUTE_VIEWER": "false",
            **env,
        }
        self.ray = ray
        self.port = free_port()
        self.server: Server | None = None
        self.workers: list[Process] = []
        self._logs = 0

    def start_api(self) -> Server:
        """The API on this cluster's port (the same one after a restart)."""
        self._logs += 1
        self.server = Server(self.env, self.tmp / f"api-{self._logs}.log", self.port)
        return self.server

    def start_worker(self, slots: int = 1) -> Process:
        self._logs += 1
        worker = Process(["worker", "--slots", str(slots)], self.env, self.tmp / f"worker-{self._logs}.log")
        self.workers.append(worker)
        return worker

    @property
    def url(self) -> str:
        assert self.server is not None
        return self.server.url

    def close(self) -> None:
        for worker in self.workers:
            worker.terminate(timeout=30)
        if self.server is not None:
            self.server.terminate(timeout=30)


def submit(client: httpx.Client, field_id: str, seed: int, episodes: int, algorithm: str = "qlearning") -> dict[str, Any]:
    response = client.post(
        "/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": algorithm, "episodes": episodes, "seed": seed}
    )
    assert response.status_code == 202, response.text
    job: dict[str, Any] = response.json()
    return job


def wait_all(client: httpx.Client, ids: list[str], timeout: float) -> list[dict[str, Any]]:
    """Poll until every job is terminal; returns them in ``ids`` order."""
    deadline = time.monotonic() + timeout
    jobs: dict[str, dict[str, Any]] = {}
    while time.monotonic() < deadline:
        for job_id in ids:
            if job_id not in jobs or jobs[job_id]["status"] not in ("succeeded", "failed", "cancelled"):
                response = client.get(f"/v1/jobs/{job_id}")
                if response.status_code == 200:
                    jobs[job_id] = response.json()
        if len(jobs) == len(ids) and all(j["status"] in ("succeeded", "failed", "cancelled") for j in jobs.values()):
            return [jobs[i] for i in ids]
        time.sleep(0.3)
    pending = {i: jobs.get(i, {}).get("status") for i in ids if jobs.get(i, {}).get("status") != "succeeded"}
    raise AssertionError(f"jobs not finished after {timeout} s: {pending}")


def job_rows(url: str, field_id: str) -> list[tuple[str, str, str | None, int]]:
    """(id, status, worker_id, attempts) of a field's jobs, read from the database itself."""
    import psycopg

    plain = url.replace("postgresql+psycopg://", "postgresql://")
    with psycopg.connect(plain) as conn:
        rows = conn.execute("SELECT id, status, worker_id, attempts FROM jobs WHERE field_id = %s", (field_id,)).fetchall()
    return [(r[0], r[1], r[2], r[3]) for r in rows]


def rss_bytes(pid: int) -> int:
    """Resident set size of ``pid`` from /proc (VmRSS)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for {pid}")
