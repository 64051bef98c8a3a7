"""Service benchmark: route queries and job submission over loopback HTTP, SQLite and PostgreSQL.

    python bench/bench_service.py [--seconds 10] [--backends sqlite postgresql]

For each backend: a `flowroute serve` with its worker trains Q-learning on Exp 1, then a server
without a worker (so training does not compete) answers
- POST /v1/jobs/{id}/paths with the 4 Exp 1 starts: sequential p50/p99, then req/s with 32
  concurrent keep-alive clients (the routes are cached after the first request);
- the same with 4 random starts per request (every route computed: rollout + planner lookup);
- POST /v1/jobs: sequential submission p50/p99 (each answered after its commit).
The client is a minimal asyncio HTTP/1.1 client so it costs the 2-core machine little CPU.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np

FLOWROUTE = str(Path(sys.executable).with_name("flowroute"))
PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
EXP1_STARTS = [[10, 20], [12, 80], [20, 85], [80, 10]]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(env: dict[str, str], log: Path) -> tuple[subprocess.Popen[bytes], str]:
    port = free_port()
    proc = subprocess.Popen(
        [FLOWROUTE, "serve", "--no-viewer", "--port", str(port)], env={**os.environ, **env}, stdout=log.open("ab"), stderr=subprocess.STDOUT
    )
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):
        try:
            if httpx.get(f"{url}/healthz", timeout=1).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.2)
    raise RuntimeError(f"server did not start, see {log}")


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGTERM)
    proc.wait(60)


async def request(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, path: str, body: bytes) -> int:
    writer.write(
        f"POST {path} HTTP/1.1\r\nHost: bench\r\nContent-Type: application/json\r\nContent-Length: {len(body)}\r\n\r\n".encode() + body
    )
    head = await reader.readuntil(b"\r\n\r\n")
    status = int(head.split(b" ", 2)[1])
    length = next(int(line.split(b":")[1]) for line in head.split(b"\r\n") if line.lower().startswith(b"content-length"))
    await reader.readexactly(length)
    return status


async def latencies(port: int, path: str, bodies: list[bytes]) -> list[float]:
    reader, writer = await asyncio.open_connection("127.0.0.1", port)
    out = []
    for body in bodies:
        t = time.perf_counter()
        assert await request(reader, writer, path, body) in (200, 202)
        out.append(time.perf_counter() - t)
    writer.close()
    return out


async def throughput(port: int, path: str, make_body: Any, clients: int, seconds: float) -> float:
    done = 0
    deadline = time.perf_counter() + seconds

    async def one() -> None:
        nonlocal done
        reader, writer = await asyncio.open_connection("127.0.0.1", port)
        while time.perf_counter() < deadline:
            assert await request(reader, writer, path, make_body()) == 200
            done += 1
        writer.close()

    t = time.perf_counter()
    await asyncio.gather(*(one() for _ in range(clients)))
    return done / (time.perf_counter() - t)


def ms(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values) * 1000, q))


@contextmanager
def scratch_database(backend: str, tmp: Path, prefix: str) -> Iterator[str]:
    """The URL of a fresh database for one benchmark run: a SQLite file in ``tmp``, or a PostgreSQL schema dropped after."""
    schema = f"{prefix}_{uuid.uuid4().hex[:8]}"
    if backend == "sqlite":
        yield f"sqlite:///{tmp / f'{schema}.db'}"
        return
    import psycopg

    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f"CREATE SCHEMA {schema}")
    try:
        yield f"postgresql+psycopg://postgres@127.0.0.1:5432/test?options=-csearch_path%3D{schema}"
    finally:
        with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
            conn.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")


def bench_backend(backend: str, seconds: float, tmp: Path) -> dict[str, float]:
    with scratch_database(backend, tmp, "flowroute_bench") as url:
        env = {"DATABASE_URL": url, "FLOWROUTE_DEMO_JOB": "false", "FLOWROUTE_POLL_SECONDS": "0.1"}
        proc, base = start_server(env, tmp / f"{backend}-train.log")
        with httpx.Client(base_url=base, timeout=120) as c:
            field = next(f for f in c.get("/v1/fields").json()["items"] if f["name"] == "paper-exp1")
            job = c.post("/v1/jobs", json={"field_id": field["id"], "goal": [110, 90], "algorithm": "qlearning", "episodes": 20000}).json()
            while (status := c.get(f"/v1/jobs/{job['id']}").json()["status"]) not in ("succeeded", "failed"):
                time.sleep(0.5)
            assert status == "succeeded"
        stop(proc)
        proc, base = start_server({**env, "FLOWROUTE_EMBEDDED_WORKER": "false"}, tmp / f"{backend}-bench.log")
        port = int(base.rsplit(":", 1)[1])
        path = f"/v1/jobs/{job['id']}/paths"
        fixed = json.dumps({"starts": EXP1_STARTS}).encode()
        rng = random.Random(0)

        def random_body() -> bytes:
            return json.dumps({"starts": [[round(rng.uniform(2, 100), 3), round(rng.uniform(2, 80), 3)] for _ in range(4)]}).encode()

        asyncio.run(latencies(port, path, [fixed] * 20))  # warm: planner search, caches
        seq = asyncio.run(latencies(port, path, [fixed] * 1000))
        rps = asyncio.run(throughput(port, path, lambda: fixed, 32, seconds))
        seq_random = asyncio.run(latencies(port, path, [random_body() for _ in range(300)]))
        rps_random = asyncio.run(throughput(port, path, random_body, 32, seconds))
        submit = json.dumps({"field_id": field["id"], "goal": [110, 90], "algorithm": "qlearning", "episodes": 1000}).encode()
        asyncio.run(latencies(port, "/v1/jobs", [submit] * 10))
        sub = asyncio.run(latencies(port, "/v1/jobs", [submit] * 300))
        stop(proc)
        return {
            "paths_p50": ms(seq, 50),
            "paths_p99": ms(seq, 99),
            "paths_rps32": rps,
            "random_p50": ms(seq_random, 50),
            "random_p99": ms(seq_random, 99),
            "random_rps32": rps_random,
            "submit_p50": ms(sub, 50),
            "submit_p99": ms(sub, 99),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=10.0, help="duration of each throughput run")
    parser.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"])
    args = parser.parse_args()
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backends:
            rows[backend] = bench_backend(backend, args.seconds, Path(tmp))
    print(
        f"{'backend':<11} {'paths p50 ms':>12} {'p99 ms':>8} {'req/s x32':>10} | {'random p50':>10} {'p99':>7} {'req/s x32':>10} | {'submit p50 ms':>13} {'p99':>7}"
    )
    for backend, r in rows.items():
        print(
            f"{backend:<11} {r['paths_p50']:>12.2f} {r['paths_p99']:>8.2f} {r['paths_rps32']:>10.0f} | "
            f"{r['random_p50']:>10.2f} {r['random_p99']:>7.2f} {r['random_rps32']:>10.0f} | {r['submit_p50']:>13.2f} {r['submit_p99']:>7.2f}"
        )


if __name__ == "__main__":
    main()
