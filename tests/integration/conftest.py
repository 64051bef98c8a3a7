"""Real parts only: `flowroute serve` / `flowroute worker` subprocesses over HTTP, a real SQLite
file, a real PostgreSQL schema (unique per use, dropped afterwards), real Ray.

The main SQLite server starts its own local Ray on demand (the embedded default); every other
process connects to one Ray head started for the session (``RAY_ADDRESS``), which keeps start-up
short on two cores. Timeouts are shortened through the FLOWROUTE_* settings.
"""

from __future__ import annotations

import contextlib
import glob
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
FLOWROUTE = str(Path(sys.executable).with_name("flowroute"))
FAST = {
    "FLOWROUTE_POLL_SECONDS": "0.1",
    "FLOWROUTE_HEARTBEAT_SECONDS": "0.5",
    "FLOWROUTE_STALE_SECONDS": "3",
    "FLOWROUTE_PROGRESS_SECONDS": "0.3",
    "FLOWROUTE_MAX_EPISODES": "400000",
    "FLOWROUTE_DEMO_JOB": "false",
    "FLOWROUTE_VIEWER": "false",
    "FLOWROUTE_RAY_NUM_CPUS": "2",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def postgres_available() -> bool:
    try:
        import psycopg

        with psycopg.connect(PG_ADMIN, connect_timeout=3):
            return True
    except Exception:
        return False


class Database:
    """A fresh database for one server family: a SQLite file or a PostgreSQL schema."""

    def __init__(self, backend: str, tmp: Path) -> None:
        self.backend = backend
        self.schema = f"flowroute_it_{uuid.uuid4().hex[:10]}"
        if backend == "sqlite":
            self.url = f"sqlite:///{tmp / 'flowroute.db'}"
        else:
            import psycopg

            with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
                conn.execute(f"CREATE SCHEMA {self.schema}")
            self.url = f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{self.schema}"

    def drop(self) -> None:
        if self.backend == "postgresql":
            import psycopg

            with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
                conn.execute(f"DROP SCHEMA IF EXISTS {self.schema} CASCADE")


class Process:
    """A `flowroute` subprocess in its own process group, logging to a file."""

    def __init__(self, args: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self._file = log.open("ab")
        self.proc = subprocess.Popen(
            [FLOWROUTE, *args], env={**os.environ, **env}, stdout=self._file, stderr=subprocess.STDOUT, start_new_session=True
        )

    def terminate(self, timeout: float = 60) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.kill()
        self._file.close()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)


class Server(Process):
    """`flowroute serve` on a free port; ``url`` once /healthz answers."""

    def __init__(self, env: dict[str, str], log: Path, port: int | None = None) -> None:
        self.port = port or free_port()  # a given port lets a restarted server keep its clients' URL
        super().__init__(["serve", "--port", str(self.port)], env, log)
        self.url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with {self.proc.returncode}: {log.read_text()[-3000:]}")
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1).status_code == 200:
                    return
            except httpx.HTTPError:
                pass
            time.sleep(0.2)
        raise RuntimeError(f"server did not start: {log.read_text()[-3000:]}")


def descendants(root: int) -> list[int]:
    """Pids of every descendant of ``root`` now, from /proc."""
    children: dict[int, list[int]] = {}
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = Path(stat).read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.split("/")[2]))
    out, stack = [], [root]
    while stack:
        for child in children.get(stack.pop(), []):
            out.append(child)
            stack.append(child)
    return out


@pytest.fixture(scope="session")
def ray_head(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """One Ray head for the session's extra servers and workers (stopped with its own process group)."""
    port = free_port()
    log = tmp_path_factory.mktemp("ray") / "head.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
             "--object-store-memory=100000000", "--disable-usage-stats"],
            stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
            env={**os.environ, "RAY_DISABLE_FAILURE_SIGNAL_HANDLER": "1"},
        )  # fmt: skip
    deadline = time.monotonic() + 120
    while "Ray runtime started" not in log.read_text():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"ray head failed: {log.read_text()[-2000:]}")
        time.sleep(0.2)
    yield f"127.0.0.1:{port}"
    # Killed at once: nothing of it is kept, and its graceful stop (SIGTERM) took over 10 s on 2 cores, at the
    # end of each xdist worker's run.
    pids = descendants(proc.pid)
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGKILL)
    for pid in pids:  # what left the process group
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(10)


@pytest.fixture(scope="session")
def chromium() -> Iterator[Any]:
    """One headless Debian Chromium (Playwright) for the browser modules; each opens its own pages on it."""
    sync_playwright = pytest.importorskip("playwright.sync_api").sync_playwright
    from tests.integration.sandbox import launch_chromium

    with sync_playwright() as p:
        browser = launch_chromium(p)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="session")
def viewer_sandbox(ray_head: str) -> Iterator[Any]:
    """One ``flowroute serve`` on a temp SQLite file (``tests/integration/sandbox.py``), joined to the session's Ray
    head, for the viewer's browser modules (xdist group ``browser``): each seeds it with its own fields and jobs and
    starts its own viewer on it. One server and one Ray for all of them instead of one each (15-30 s apiece on 2 cores)."""
    from tests.integration.sandbox import Sandbox

    sandbox = Sandbox(ray_address=ray_head)
    try:
        yield sandbox
    finally:
        sandbox.close()


BACKENDS = ["sqlite", "postgresql"]

SERVER_LOGS: dict[str, Path] = {}
"""The log file of each long-lived ``service``, by URL, for tests that show it when they fail."""


def server_log_tail(url: str, chars: int = 6000) -> str:
    log = SERVER_LOGS.get(url)
    return log.read_text(errors="replace")[-chars:] if log is not None else "(no log)"


@pytest.fixture(params=BACKENDS)
def backend(request: pytest.FixtureRequest) -> str:
    if request.param == "postgresql" and not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    return str(request.param)


@pytest.fixture
def database(backend: str, tmp_path: Path) -> Iterator[Database]:
    db = Database(backend, tmp_path)
    yield db
    db.drop()


@pytest.fixture(scope="session", params=BACKENDS)
def service(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The long-lived server of one backend: API + embedded worker."""
    if request.param == "postgresql" and not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    tmp = tmp_path_factory.mktemp(f"service-{request.param}")
    db = Database(str(request.param), tmp)
    env = {**FAST, "DATABASE_URL": db.url, "FLOWROUTE_WORKER_SLOTS": "2"}
    if request.param == "postgresql":
        env["RAY_ADDRESS"] = request.getfixturevalue("ray_head")
    server = Server(env, tmp / "server.log")
    SERVER_LOGS[server.url] = server.log
    try:
        yield server.url
    finally:
        server.terminate()
        db.drop()


@pytest.fixture
def client(service: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=service, timeout=60) as c:
        yield c


def wait_for_job(client: httpx.Client, job_id: str, statuses: set[str], timeout: float = 120, check: Any = None) -> dict[str, Any]:
    """Poll a job until its status is in ``statuses`` (and ``check(job)`` holds, if given)."""
    deadline = time.monotonic() + timeout
    job: dict[str, Any] = {}
    while time.monotonic() < deadline:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["status"] in statuses and (check is None or check(job)):
            return job
        if job["status"] in {"failed"} - statuses:
            raise AssertionError(f"job failed: {job['error']}")
        time.sleep(0.2)
    raise AssertionError(f"job {job_id} still {job.get('status')} after {timeout} s: {job}")


def unique_field(client: httpx.Client, tag: float, obstacles: bool = False) -> str:
    """A field of its own for one test (an Exp 1 variant with a slightly different vortex), so counts are per test."""
    body = {
        "source": "lamb",
        "name": f"test-{tag}",
        "bounds": {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100},
        "vortices": [
            {"x": 30, "y": 30, "delta": 10, "gamma": -50},
            {"x": 70, "y": 70, "delta": 10, "gamma": 50},
            {"x": 30, "y": 70, "delta": 10, "gamma": 50},
            {"x": 70, "y": 30, "delta": 10, "gamma": 50 + tag},
        ],
        "starts": [[10, 20], [12, 80], [20, 85], [80, 10]],
    }
    response = client.post("/v1/fields", json=body)
    assert response.status_code in (200, 201), response.text
    return str(response.json()["id"])
