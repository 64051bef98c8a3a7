"""The cluster on one machine: a Ray head, PostgreSQL, the API and two workers as separate
processes; a batch of jobs all succeed and both workers did some of them."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.integration.conftest import unique_field
from tests.production.conftest import Cluster, PrivatePostgres, RayHead, job_rows, submit, wait_all

pytestmark = [pytest.mark.production, pytest.mark.timeout(150)]


@pytest.fixture
def cluster(postgres: PrivatePostgres, ray_cluster: RayHead, tmp_path: Path) -> Iterator[Cluster]:
    running = Cluster(postgres.create_database(), ray_cluster, tmp_path)
    running.start_api()
    yield running
    running.close()


def test_eight_jobs_spread_over_two_workers(cluster: Cluster) -> None:
    workers = [cluster.start_worker(slots=1), cluster.start_worker(slots=1)]
    with httpx.Client(base_url=cluster.url, timeout=60) as client:
        field_id = unique_field(client, 6.0)
        ids = [submit(client, field_id, seed, episodes=800)["id"] for seed in range(8)]
        jobs = wait_all(client, ids, timeout=120)
        assert [j["status"] for j in jobs] == ["succeeded"] * 8, [j["error"] for j in jobs]
        assert all(j["progress"]["episodes_done"] == 800 and j["attempts"] == 1 for j in jobs)
        routes = client.post(f"/v1/jobs/{ids[0]}/paths", json={"starts": [[10, 20], [80, 10]]})
        assert routes.status_code == 200 and len(routes.json()["paths"]) == 2
        ready = client.get("/readyz").json()
        assert ready["workers"] == 2
    rows = job_rows(cluster.env["DATABASE_URL"], field_id)
    assert len(rows) == 8 and {r[0] for r in rows} == set(ids)
    pids = {int(str(r[2]).rsplit("-", 1)[1]) for r in rows}
    assert pids == {w.proc.pid for w in workers}, f"jobs ran on {pids}, workers are {[w.proc.pid for w in workers]}"
