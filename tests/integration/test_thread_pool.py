"""A burst larger than the API's thread pool, on SQLite: every request is answered.

FastAPI validates a sync route's answer on the thread pool, and used to close the request's session
only after that. On SQLite an open transaction, a read too, holds the process's write turn: once
every pool thread waited for that turn, the answer holding it waited for a thread, and the burst
stood still until the 30 s turn timeout answered 503 (50 concurrent submissions in CI). A pool of
three threads makes that certain on the old code; routes now end their transaction themselves."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import FAST, Database, Server, unique_field

pytestmark = pytest.mark.spread

GOAL = [110, 90]


def test_a_burst_on_three_threads_is_answered_without_a_stall(tmp_path: Path) -> None:
    database = Database("sqlite", tmp_path)
    env = {**FAST, "DATABASE_URL": database.url, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_API_THREADS": "3"}
    server = Server(env, tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            field_id = unique_field(client, 7.0)
            job = client.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 100})
            assert job.status_code == 202, job.text

            def request(i: int) -> tuple[int, str]:
                try:
                    with httpx.Client(base_url=server.url, timeout=40) as c:
                        if i % 3 == 0:
                            r = c.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": 100, "seed": i})
                        else:
                            r = c.get(f"/v1/jobs/{job.json()['id']}") if i % 3 == 1 else c.get("/v1/fields")
                    return r.status_code, r.text[:200]
                except httpx.TransportError as exc:
                    return 0, repr(exc)

            started = time.monotonic()
            with ThreadPoolExecutor(30) as pool:
                answers = list(pool.map(request, range(60)))
            elapsed = time.monotonic() - started
        refused = [a for a in answers if a[0] not in (200, 202)]
        assert not refused, f"{len(refused)} of 60 refused after {elapsed:.1f} s: {refused[:3]}\n{server.log.read_text()[-4000:]}"
        assert elapsed < 20, f"the burst took {elapsed:.1f} s: it stood still (the turn timeout is 30 s)"
    finally:
        server.terminate()
