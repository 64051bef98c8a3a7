"""Faults on the one-machine cluster, each bounded: a worker SIGKILLed mid-training, PostgreSQL
stopped while jobs run, the API restarted under load, a Ray task's process killed. After each,
every accepted job finishes exactly once."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.integration.conftest import unique_field, wait_for_job
from tests.production.conftest import GOAL, Cluster, PrivatePostgres, RayHead, job_rows, submit, wait_all

pytestmark = [pytest.mark.production, pytest.mark.timeout(150)]

LONG = 30_000
"""Episodes of a job that is still training when the fault strikes (seconds here; a retry trains them all again)."""


def worker_pid(worker_id: str | None) -> int:
    return int(str(worker_id).rsplit("-", 1)[1])


@pytest.fixture
def cluster(postgres: PrivatePostgres, ray_cluster: RayHead, tmp_path: Path) -> Iterator[Cluster]:
    running = Cluster(postgres.create_database(), ray_cluster, tmp_path)
    yield running
    running.close()


def test_worker_sigkilled_mid_training_is_retried_by_the_other(cluster: Cluster) -> None:
    cluster.start_api()
    workers = {w.proc.pid: w for w in (cluster.start_worker(), cluster.start_worker())}
    with httpx.Client(base_url=cluster.url, timeout=60) as client:
        field_id = unique_field(client, 6.1)
        job = submit(client, field_id, 0, LONG)
        wait_for_job(client, job["id"], {"running"}, timeout=60, check=lambda j: j["progress"]["episodes_done"] > 0)
        [(_, _, owner, attempts)] = job_rows(cluster.env["DATABASE_URL"], field_id)
        assert attempts == 1
        victim = workers[worker_pid(owner)]
        victim.kill()
        done = wait_for_job(client, job["id"], {"succeeded"}, timeout=120)
        assert done["attempts"] == 2 and done["progress"]["episodes_done"] == LONG
    [(_, _, finisher, _)] = job_rows(cluster.env["DATABASE_URL"], field_id)
    assert worker_pid(finisher) != victim.proc.pid and worker_pid(finisher) in workers


def test_ray_task_process_killed_is_retried(cluster: Cluster) -> None:
    cluster.start_api()
    cluster.start_worker()
    with httpx.Client(base_url=cluster.url, timeout=60) as client:
        field_id = unique_field(client, 6.2)
        job = submit(client, field_id, 0, LONG)
        wait_for_job(client, job["id"], {"running"}, timeout=60, check=lambda j: j["progress"]["episodes_done"] > 0)
        [task] = cluster.ray.task_processes("train_job")
        os.kill(task, signal.SIGKILL)
        done = wait_for_job(client, job["id"], {"succeeded"}, timeout=120)
        assert done["attempts"] == 2 and done["progress"]["episodes_done"] == LONG
    assert len(job_rows(cluster.env["DATABASE_URL"], field_id)) == 1


def test_postgres_outage_answers_503_then_recovers(cluster: Cluster, postgres: PrivatePostgres) -> None:
    # Heartbeats older than this requeue a job; the outage is shorter, so running jobs keep their worker.
    cluster.env["FLOWROUTE_STALE_SECONDS"] = "15"
    cluster.start_api()
    cluster.start_worker()
    cluster.start_worker()
    with httpx.Client(base_url=cluster.url, timeout=30) as client:
        field_id = unique_field(client, 6.3)
        # 20,000 episodes train for about 5 s: 8,000 trained in 1.9 s, and on a loaded machine the first job had
        # finished before a poll saw its progress (its progress is visible only while it trains).
        ids = [submit(client, field_id, seed, 20_000)["id"] for seed in range(4)]
        wait_for_job(client, ids[0], {"running"}, timeout=60, check=lambda j: j["progress"]["episodes_done"] > 0)
        postgres.stop()
        try:
            answers = []
            outage_end = time.monotonic() + 5
            while time.monotonic() < outage_end:
                for response in (
                    client.get(f"/v1/jobs/{ids[0]}"),
                    client.get("/v1/jobs", params={"field_id": field_id}),
                    client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 100}),
                ):
                    answers.append((response.status_code, response.json()["detail"]["code"], response.headers.get("retry-after")))
                time.sleep(0.2)
            ready = client.get("/readyz")
        finally:
            postgres.start()
        assert len(answers) >= 9
        assert set(answers) == {(503, "database_unavailable", "2")}, set(answers)
        assert ready.status_code == 503 and ready.json()["status"] == "unavailable"
        deadline = time.monotonic() + 30
        while client.get(f"/v1/jobs/{ids[0]}").status_code != 200:
            assert time.monotonic() < deadline, "the API did not recover"
            time.sleep(0.3)
        ids.append(submit(client, field_id, 9, 300)["id"])
        jobs = wait_all(client, ids, timeout=120)
        assert [j["status"] for j in jobs] == ["succeeded"] * 5, [j["error"] for j in jobs]
    assert {r[0] for r in job_rows(cluster.env["DATABASE_URL"], field_id)} == set(ids)


def test_api_restart_under_load_loses_and_duplicates_nothing(cluster: Cluster) -> None:
    api = cluster.start_api()
    cluster.start_worker()
    cluster.start_worker()
    with httpx.Client(base_url=cluster.url, timeout=30) as client:
        field_id = unique_field(client, 6.4)
    accepted: list[str] = []
    refused: list[str] = []
    server_errors: list[int] = []
    stop = threading.Event()
    lock = threading.Lock()

    def client_loop(index: int) -> None:
        """Submit paced jobs until told to stop; a connection refused during the restart is simply not accepted."""
        with httpx.Client(base_url=cluster.url, timeout=30) as c:
            for n in range(10_000):
                if stop.is_set():
                    return
                body: dict[str, Any] = {
                    "field_id": field_id,
                    "goal": GOAL,
                    "algorithm": "qlearning",
                    "episodes": 200,
                    "seed": index * 10_000 + n,
                }
                try:
                    response = c.post("/v1/jobs", json=body)
                except httpx.TransportError as exc:
                    with lock:
                        refused.append(type(exc).__name__)
                    time.sleep(0.1)
                    continue
                with lock:
                    if response.status_code == 202:
                        accepted.append(response.json()["id"])
                    elif response.status_code >= 500:
                        server_errors.append(response.status_code)
                time.sleep(0.15)

    def accepted_count() -> int:
        with lock:
            return len(accepted)

    def wait_accepted(n: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while accepted_count() < n:
            assert time.monotonic() < deadline, f"only {accepted_count()} accepted"
            time.sleep(0.05)

    threads = [threading.Thread(target=client_loop, args=(i,)) for i in range(4)]
    for t in threads:
        t.start()
    try:
        wait_accepted(10, 60)
        api.terminate(timeout=30)
        assert api.proc.returncode in (0, -signal.SIGTERM)  # uvicorn re-raises SIGTERM after its graceful shutdown
        before = accepted_count()
        cluster.start_api()
        wait_accepted(before + 10, 60)
    finally:
        stop.set()
        for t in threads:
            t.join(60)
    assert not server_errors
    assert len(set(accepted)) == len(accepted) >= 20
    with httpx.Client(base_url=cluster.url, timeout=60) as client:
        jobs = wait_all(client, accepted, timeout=120)
        assert {j["status"] for j in jobs} == {"succeeded"}
        assert client.get("/v1/jobs", params={"field_id": field_id, "limit": 1}).json()["count"] == len(accepted)
    rows = job_rows(cluster.env["DATABASE_URL"], field_id)
    assert sorted(r[0] for r in rows) == sorted(accepted)
    assert all(r[3] == 1 for r in rows)
