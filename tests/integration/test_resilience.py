"""Nothing accepted is lost: a worker killed mid-training, an API restarted with queued jobs."""

from __future__ import annotations

import signal
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import FAST, Database, Process, Server, unique_field, wait_for_job

pytestmark = pytest.mark.spread

GOAL = [110, 90]
LONG = 40_000
"""Episodes of a job still training when its worker is killed (seconds; the retry trains them all again)."""
SHORT = 20_000
"""Episodes of a job still training when the API restarts (its slot is claimed at once)."""


def test_worker_killed_mid_training_is_retried(database: Database, ray_head: str, tmp_path: Path) -> None:
    env = {
        **FAST,
        "DATABASE_URL": database.url,
        "RAY_ADDRESS": ray_head,
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_WORKER_SLOTS": "1",
    }
    server = Server(env, tmp_path / "server.log")
    first = Process(["worker"], env, tmp_path / "worker-1.log")
    second = None
    try:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            field_id = unique_field(client, 1.0)
            job = client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": LONG}).json()
            running = wait_for_job(client, job["id"], {"running"}, timeout=90, check=lambda j: j["progress"]["episodes_done"] > 0)
            assert running["attempts"] == 1 and running["progress"]["episodes_done"] < LONG
            first.kill()
            second = Process(["worker"], env, tmp_path / "worker-2.log")
            done = wait_for_job(client, job["id"], {"succeeded"}, timeout=120)
            assert done["attempts"] == 2 and done["progress"]["episodes_done"] == LONG
            assert client.get("/v1/jobs", params={"field_id": field_id}).json()["count"] == 1
    finally:
        for p in (first, second):
            if p is not None:
                p.terminate()
        server.terminate()


def test_job_fails_with_the_reason_after_max_attempts(database: Database, ray_head: str, tmp_path: Path) -> None:
    env = {
        **FAST,
        "DATABASE_URL": database.url,
        "RAY_ADDRESS": ray_head,
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_MAX_ATTEMPTS": "1",
    }
    server = Server(env, tmp_path / "server.log")
    worker = Process(["worker"], env, tmp_path / "worker.log")
    reaper = None
    try:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            field_id = unique_field(client, 1.1)
            job = client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 400000}).json()
            wait_for_job(client, job["id"], {"running"}, timeout=90, check=lambda j: j["progress"]["episodes_done"] > 0)
            worker.kill()
            reaper = Process(["worker"], env, tmp_path / "reaper.log")
            failed = wait_for_job(client, job["id"], {"failed"}, timeout=60)
            assert failed["attempts"] == 1 and "worker lost" in failed["error"]
    finally:
        for p in (worker, reaper):
            if p is not None:
                p.terminate()
        server.terminate()


def test_api_restart_with_queued_jobs_loses_nothing(database: Database, ray_head: str, tmp_path: Path) -> None:
    env = {**FAST, "DATABASE_URL": database.url, "RAY_ADDRESS": ray_head}
    server = Server({**env, "FLOWROUTE_EMBEDDED_WORKER": "false"}, tmp_path / "server-1.log")
    with httpx.Client(base_url=server.url, timeout=60) as client:
        field_id = unique_field(client, 1.2)
        ids = [
            client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 300, "seed": s}).json()[
                "id"
            ]
            for s in range(8)
        ]
        cancelled = client.delete(f"/v1/jobs/{ids[-1]}").json()
        assert cancelled["status"] == "cancelled" and cancelled["started_at"] is None
        assert client.get("/v1/jobs", params={"field_id": field_id, "status": "queued"}).json()["count"] == 7
    server.terminate()
    assert server.proc.returncode in (0, -signal.SIGTERM)  # uvicorn re-raises the signal after its clean shutdown

    restarted = Server(env, tmp_path / "server-2.log")
    try:
        with httpx.Client(base_url=restarted.url, timeout=60) as client:
            for job_id in ids[:-1]:
                wait_for_job(client, job_id, {"succeeded"}, timeout=120)
            listed = client.get("/v1/jobs", params={"field_id": field_id, "limit": 100}).json()
            assert listed["count"] == 8 and {j["id"] for j in listed["items"]} == set(ids)
            assert client.get(f"/v1/jobs/{ids[-1]}").json()["status"] == "cancelled"
        # A clean SIGTERM while jobs run gives them back; the next start finishes them.
        with httpx.Client(base_url=restarted.url, timeout=60) as client:
            more = [
                client.post(
                    "/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": SHORT, "seed": s}
                ).json()["id"]
                for s in range(3)
            ]
            wait_for_job(client, more[0], {"running"}, timeout=60)
    finally:
        restarted.terminate()
    assert restarted.proc.returncode in (0, -signal.SIGTERM)
    third = Server(env, tmp_path / "server-3.log")
    try:
        with httpx.Client(base_url=third.url, timeout=60) as client:
            for job_id in more:
                assert wait_for_job(client, job_id, {"succeeded"}, timeout=120)["attempts"] == 1
    finally:
        third.terminate()
