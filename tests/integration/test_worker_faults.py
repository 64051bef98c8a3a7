"""Issue 18 (Low): the worker's faults are visible and short: a cancelled batch's running jobs stop within
a second or two, and a Ray that cannot start makes readiness false with a reason on the queue.

The batch test runs on the long-lived ``service`` of conftest (a real `flowroute serve` with its
embedded worker and Ray); the Ray test starts its own server pointed at an address where nothing
listens. Both failed on the code before the fix.
"""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import FAST, Database, Server, free_port, unique_field, wait_for_job

GOAL = [100, 50]


@pytest.mark.alone  # a wall-clock bound: nothing else on the machine meanwhile (tests/conftest.py)
@pytest.mark.parametrize("service", ["sqlite"], indirect=True)  # the worker's loop, not the database: one backend keeps CI short
def test_running_jobs_of_a_cancelled_batch_stop_within_two_seconds(client: httpx.Client) -> None:
    """Long episodes (``max_steps`` 20,000 while Q-learning still wanders) made a progress report, and so a
    cancel, wait for 500 episodes of compiled steps: 28-31 s."""
    field = unique_field(client, 0.7 + time.time() % 1)
    body = {"field_id": field, "goal": GOAL, "algorithms": ["qlearning"], "seeds": 2, "episodes": 200_000, "max_steps": 20_000}
    created = client.post("/v1/batches", json=body)
    assert created.status_code == 202, created.text
    batch = created.json()
    for job_id in batch["job_ids"]:
        wait_for_job(client, job_id, {"running"}, timeout=60)
    time.sleep(1.0)  # both are inside their first chunks of episodes
    started = time.monotonic()
    assert client.delete(f"/v1/batches/{batch['id']}").status_code == 200
    for job_id in batch["job_ids"]:
        job = wait_for_job(client, job_id, {"cancelled"}, timeout=40)
        assert job["error"] is None or "stopped responding" not in job["error"], job["error"]
    seconds = time.monotonic() - started
    assert seconds < 3.0, f"the running jobs stopped {seconds:.1f} s after the cancel"


@pytest.mark.parametrize("backend", ["sqlite"])
def test_a_ray_that_cannot_start_makes_readiness_false_with_a_reason(database: Database, tmp_path: Path) -> None:
    """``ray.init`` at an address where nothing listens hangs for minutes: the worker's heartbeat still said
    "ready" and the job stayed queued with no reason."""
    env = {**FAST, "DATABASE_URL": database.url, "RAY_ADDRESS": f"127.0.0.1:{free_port()}", "FLOWROUTE_RAY_START_SECONDS": "2"}
    server = Server(env, tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.url, timeout=30) as client:
            job = client.post("/v1/jobs", json={"field_id": unique_field(client, 0.8), "goal": GOAL, "algorithm": "qlearning", "episodes": 100})
            assert job.status_code == 202, job.text
            deadline = time.monotonic() + 20
            ready = client.get("/readyz")
            while time.monotonic() < deadline and (ready.status_code == 200 or "reason" not in ready.json()):
                time.sleep(0.3)
                ready = client.get("/readyz")
            assert ready.status_code == 503, ready.text
            reason = ready.json()["reason"]
            assert "Ray at 127.0.0.1:" in reason and "has not started after" in reason, reason
            queued = client.get(f"/v1/jobs/{job.json()['id']}").json()
            assert queued["status"] == "queued" and queued["error"].startswith("waiting: Ray at 127.0.0.1:"), queued
    finally:
        server.terminate(timeout=20)
