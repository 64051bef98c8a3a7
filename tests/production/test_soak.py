"""The soak run of ``bench/soak.py``, shortened: concurrent submissions and path queries on the
PostgreSQL + Ray cluster; no 5xx, every job succeeds, API and worker memory flat after warm-up."""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from bench.soak import prepare, run_load, wait_jobs
from tests.production.conftest import Cluster, PrivatePostgres, RayHead

pytestmark = [pytest.mark.production, pytest.mark.timeout(150)]

SUBMISSIONS, QUERIES, CLIENTS = 40, 1000, 32


def test_bounded_soak_has_no_5xx_and_flat_memory(postgres: PrivatePostgres, ray_cluster: RayHead, tmp_path: Path) -> None:
    cluster = Cluster(postgres.create_database(), ray_cluster, tmp_path, FLOWROUTE_DEMO_FIELD="false")
    try:
        api = cluster.start_api()
        worker = cluster.start_worker(slots=2)
        field_id, job_id = prepare(cluster.url, episodes=1500, timeout=90)
        pids = {"api": api.proc.pid, "worker": worker.proc.pid}
        result = asyncio.run(run_load(cluster.url, field_id, job_id, SUBMISSIONS, QUERIES, CLIENTS, pids))
        assert result.statuses == {202: SUBMISSIONS, 200: QUERIES} and not result.transport_errors, result.transport_errors
        assert wait_jobs(cluster.url, result.job_ids, timeout=90) == {"succeeded": SUBMISSIONS}
        for name in pids:
            warm = result.rss_at_warmup(name)
            assert result.rss_growth(name) <= max(48.0, 0.1 * warm), (name, result.rss[name])
    finally:
        cluster.close()
