"""Soak/load test: job submissions and path queries from concurrent async clients against a real
API and worker, counting 5xx answers and sampling both processes' memory (RSS from /proc).

    python -m bench.soak                      # 200 submissions, 5,000 path queries, 32 clients, SQLite
    DATABASE_URL=postgresql://... python -m bench.soak --submissions 200 --queries 5000

Starts ``flowroute serve`` (no embedded worker) and one ``flowroute worker`` (a local Ray, or
the cluster at ``RAY_ADDRESS``), trains one policy to route with, then runs the mix and prints
a table. Traffic goes to 127.0.0.1 only; every loop is bounded in count and time.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from app.services.demo import EXP1, EXP1_GOAL

GOAL = list(EXP1_GOAL)
STARTS = EXP1["starts"]
FIELD = {**EXP1, "name": "soak"}  # the demo's Exp 1 spec (the name does not count for identity)
WARMUP_FRACTION = 0.2
"""Share of the requests after which memory is expected to have settled (caches filled, code paths compiled)."""


def rss_mib(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError(f"no VmRSS for {pid}")


@dataclass
class SoakResult:
    """What one load run saw: latencies (s) per kind, status counts, and RSS (MiB) samples per process."""

    latencies: dict[str, list[float]] = field(default_factory=lambda: {"submit": [], "paths": []})
    statuses: dict[int, int] = field(default_factory=dict)
    transport_errors: dict[str, int] = field(default_factory=dict)
    """Requests that got no HTTP answer, by exception type."""
    job_ids: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    rss: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    """name -> [(fraction of requests done, MiB)]."""

    @property
    def server_errors(self) -> int:
        return sum(n for code, n in self.statuses.items() if code >= 500)

    def rss_at_warmup(self, name: str) -> float:
        after = [mib for frac, mib in self.rss[name] if frac >= WARMUP_FRACTION]
        return after[0] if after else self.rss[name][-1][1]

    def rss_growth(self, name: str) -> float:
        """MiB gained between the end of warm-up and the peak after it."""
        after = [mib for frac, mib in self.rss[name] if frac >= WARMUP_FRACTION]
        return max(after) - after[0] if after else 0.0


async def run_load(
    base_url: str, field_id: str, job_id: str, submissions: int, queries: int, clients: int, pids: dict[str, int], episodes: int = 50
) -> SoakResult:
    """Interleave ``submissions`` job submissions and ``queries`` path queries over ``clients`` connections."""
    work = ["submit"] * submissions + ["paths"] * queries
    random.Random(0).shuffle(work)
    total = len(work)
    result = SoakResult(rss={name: [(0.0, rss_mib(pid))] for name, pid in pids.items()})
    done = 0
    cursor = iter(enumerate(work))

    async def client(http: httpx.AsyncClient) -> None:
        nonlocal done
        for index, kind in cursor:
            if kind == "submit":
                body: dict[str, Any] = {"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": episodes, "seed": index}
                request = http.post("/v1/jobs", json=body)
            else:
                request = http.post(f"/v1/jobs/{job_id}/paths", json={"starts": STARTS})
            started = time.perf_counter()
            try:
                response = await request
            except httpx.TransportError as exc:
                name = f"{kind}: {type(exc).__name__}"
                result.transport_errors[name] = result.transport_errors.get(name, 0) + 1
                continue
            finally:
                done += 1
            result.latencies[kind].append(time.perf_counter() - started)
            result.statuses[response.status_code] = result.statuses.get(response.status_code, 0) + 1
            if kind == "submit" and response.status_code == 202:
                result.job_ids.append(response.json()["id"])

    async def sample() -> None:
        while done < total:
            await asyncio.sleep(0.25)
            for name, pid in pids.items():
                result.rss[name].append((done / total, rss_mib(pid)))

    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=base_url, timeout=60, limits=limits) as http:
        started = time.perf_counter()
        sampler = asyncio.create_task(sample())
        await asyncio.gather(*(client(http) for _ in range(clients)))
        result.wall_s = time.perf_counter() - started
        await sampler
    return result


def wait_jobs(base_url: str, ids: list[str], timeout: float) -> dict[str, int]:
    """Poll until every job is terminal (or ``timeout``); status -> count."""
    deadline = time.monotonic() + timeout
    pending = set(ids)
    counts: dict[str, int] = {}
    with httpx.Client(base_url=base_url, timeout=60) as http:
        while pending and time.monotonic() < deadline:
            for job_id in list(pending):
                status = http.get(f"/v1/jobs/{job_id}").json()["status"]
                if status in ("succeeded", "failed", "cancelled"):
                    pending.discard(job_id)
                    counts[status] = counts.get(status, 0) + 1
            time.sleep(0.5)
    if pending:
        counts["unfinished"] = len(pending)
    return counts


def prepare(base_url: str, episodes: int = 3000, timeout: float = 180) -> tuple[str, str]:
    """A field and one trained Q-learning policy to route with: (field id, job id)."""
    with httpx.Client(base_url=base_url, timeout=60) as http:
        field_id = http.post("/v1/fields", json=FIELD).json()["id"]
        job = http.post("/v1/jobs", json={"field_id": field_id, "goal": GOAL, "algorithm": "qlearning", "episodes": episodes}).json()
        deadline = time.monotonic() + timeout
        while (status := http.get(f"/v1/jobs/{job['id']}").json()["status"]) != "succeeded":
            if status in ("failed", "cancelled") or time.monotonic() > deadline:
                raise RuntimeError(f"the routing policy did not train: {status}")
            time.sleep(0.3)
        return field_id, str(job["id"])


def table(result: SoakResult, jobs: dict[str, int]) -> str:
    lines = [f"{'':10s} {'n':>6s} {'p50 ms':>8s} {'p99 ms':>8s} {'max ms':>8s}"]
    for kind, values in result.latencies.items():
        ms = np.asarray(values) * 1000
        if ms.size:
            lines.append(f"{kind:10s} {ms.size:6d} {np.percentile(ms, 50):8.1f} {np.percentile(ms, 99):8.1f} {ms.max():8.1f}")
    n = sum(len(v) for v in result.latencies.values())
    lines.append(f"throughput {n / result.wall_s:.0f} req/s over {result.wall_s:.1f} s; statuses {dict(sorted(result.statuses.items()))}")
    lost = sum(result.transport_errors.values())
    lines.append(f"5xx {result.server_errors}, transport errors {lost} {result.transport_errors or ''}; submitted jobs: {jobs}")
    for name in result.rss:
        first, last = result.rss[name][0][1], result.rss[name][-1][1]
        lines.append(
            f"RSS {name:7s} start {first:7.1f} MiB, after warm-up {result.rss_at_warmup(name):7.1f}, end {last:7.1f}, "
            f"growth after warm-up {result.rss_growth(name):+.1f} MiB"
        )
    return "\n".join(lines)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _spawn(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    flowroute = str(Path(sys.executable).with_name("flowroute"))
    with log.open("ab") as out:
        return subprocess.Popen([flowroute, *args], env={**os.environ, **env}, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--submissions", type=int, default=200)
    parser.add_argument("--queries", type=int, default=5000)
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--episodes", type=int, default=50, help="episodes of each submitted job")
    parser.add_argument("--job-timeout", type=float, default=300, help="seconds to wait for the submitted jobs")
    args = parser.parse_args(argv)

    tmp = Path(tempfile.mkdtemp(prefix="flowroute-soak-"))
    port = _free_port()
    env = {
        "DATABASE_URL": os.environ.get("DATABASE_URL", f"sqlite:///{tmp / 'soak.db'}"),
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_VIEWER": "false",
        "FLOWROUTE_DEMO_FIELD": "false",
        "FLOWROUTE_POLL_SECONDS": "0.1",
    }
    api = _spawn(["serve", "--no-viewer", "--port", str(port)], env, tmp / "api.log")
    worker: subprocess.Popen[bytes] | None = None
    base_url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 90
        while True:
            try:
                if httpx.get(f"{base_url}/healthz", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                if time.monotonic() > deadline or api.poll() is not None:
                    raise RuntimeError(f"the API did not start; see {tmp / 'api.log'}") from None
            time.sleep(0.2)
        worker = _spawn(["worker"], env, tmp / "worker.log")  # after the API has applied the migrations
        field_id, job_id = prepare(base_url)
        print(
            f"soak: {args.submissions} submissions + {args.queries} path queries, {args.clients} clients, {env['DATABASE_URL'].split(':')[0]}"
        )
        pids = {"api": api.pid, "worker": worker.pid}
        result = asyncio.run(run_load(base_url, field_id, job_id, args.submissions, args.queries, args.clients, pids, args.episodes))
        jobs = wait_jobs(base_url, result.job_ids, args.job_timeout)
        for name, pid in pids.items():
            result.rss[name].append((1.0, rss_mib(pid)))
        print(table(result, jobs))
        return 0 if result.server_errors == 0 and jobs.get("succeeded") == args.submissions else 1
    finally:
        procs = [p for p in (worker, api) if p is not None]
        for proc in procs:
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        for proc in procs:
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)


if __name__ == "__main__":
    sys.exit(main())
