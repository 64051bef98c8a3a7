"""Abuse benchmark: does the API stay responsive and bounded while heavy requests run?

    python bench/bench_abuse.py [--backends sqlite postgresql] [--plans 4] [--uploads 8]

For each backend, one `flowroute serve` (no embedded worker, no viewer) and, at once:
- ``--plans`` heavy ``/plan`` requests (fine vessel steps on the Exp 1 field, each its own
  planner build of several seconds, under FLOWROUTE_MAX_PLAN_WORK);
- ``--uploads`` concurrent netCDF-4 uploads (distinct files, what ``copernicusmarine.subset()``
  writes);
- ``--time-uploads`` pairs of time-axis upload attacks (issue 18): a compressed file whose window
  holds 4.3 million values (60 x 60 nodes x 1,200 hourly steps: refused before decoding, 422 on
  ``time_end``) and one of 10,000 hourly steps on a 4 x 4 grid (accepted within seconds);
- the time-varying plan attacks (issue 18), ``TIME_VARYING``, on a field with a drifting vortex:
  each strategy at a fine step, ``replan`` with a 1 mm/s vessel, 1,000 ``timed`` starts (all to be
  refused at once), and a client that hangs up after 1 s on an allowed plan (its work must stop);
- the body-scan and learner-size attacks (issue 18), ``BODY_SCANS`` and ``LEARNER_SIZES``: JSON
  bodies of a string of escaped quotes that never closes (128 KB to the 2 MiB cap; the old depth
  scan was quadratic: minutes each), the same disguised as MULTIPART/FORM-DATA, and learners too
  large to fit (a 19 GB network, ``hidden: 1e308``, a Q-table times 256 time bins): all 422 at once;
- a probe sending GET /healthz every 20 ms.
Printed: /healthz p50/p99/max while the load ran, the server's RSS before and after, and whether
it stayed up. Targets (issues 11, 18): p99 <= 100 ms, max <= 1 s, server up, RSS growth <= 300 MB.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, cast

import httpx
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from bench_service import scratch_database, start_server, stop  # beside this file: one server launcher for the benchmarks

from app.services.demo import EXP1
from tests.integration.test_field_windows import window_file
from tests.unit.currents_files import write_currents

BOX = "-45.5,-27.5,-44.5,-27.0"
TIME = "2024-03-01T11:00:00Z"
STEPS = (0.5, 0.55, 0.6, 0.65, 0.7, 0.75, 0.8, 0.85)
"""One vessel step per heavy plan: a planner of its own each (no cache hit), ~1e8 samples of work."""


TIME_VARYING: list[tuple[str, dict[str, Any]]] = [
    ("timed fine step", {"vessel": {"step_length": 0.05}, "strategy": "timed"}),
    ("static fine step", {"vessel": {"step_length": 0.05}, "strategy": "static"}),
    ("replan fine step", {"vessel": {"step_length": 0.05}, "strategy": "replan"}),
    ("replan 1 mm/s", {"vessel": {"speed": 0.001, "step_length": 1.5}, "strategy": "replan"}),
    ("1,000 timed starts", {"vessel": {"step_length": 3.0}, "starts": [[5 + (i % 40) * 0.5, 5 + (i // 40) * 0.5] for i in range(1000)]}),
    ("hang up after 1 s", {"vessel": {"step_length": 2.0}, "starts": [[10, 20], [12, 80]], "hang_up": True}),
]
"""Plans on a drifting field that used to run for minutes and take 1.3-2.6 GB: refused (422) at once, or stopped when the client goes."""


def _never_closing(size: int) -> bytes:
    return b'{"name": "' + b'\\"' * ((size - 10) // 2)


BODY_SCANS: list[tuple[str, str, str, bytes]] = [
    *[(f"{kb} KB escaped quotes #{i}", "/v1/fields", "application/json", _never_closing(kb * 1024)) for i, kb in enumerate((128, 128, 512))],
    ("2 MiB escaped quotes", "/v1/jobs", "application/json", _never_closing(2 * 1024 * 1024 - 64)),
    ("128 KB as MULTIPART/FORM-DATA", "/v1/fields", "MULTIPART/FORM-DATA; boundary=x", _never_closing(128 * 1024)),
]
"""(name, path, content type, body): bodies that are slow to scan for a quadratic scanner; each a 422."""
LEARNER_SIZES: list[tuple[str, dict[str, Any]]] = [
    ("19 GB network", {"algorithm": "dqn", "hyperparameters": {"hidden": 20_000, "n_hidden": 12}}),
    ("hidden 1e308", {"algorithm": "dqn", "hyperparameters": {"hidden": 1e308}}),
    ("1e9 replay buffer", {"algorithm": "dueling_dqn", "hyperparameters": {"buffer_size": 10**9}}),
    ("1e9 vessels", {"algorithm": "dqn", "hyperparameters": {"num_envs": 10**9}}),
    ("500 x 500 x 256 Q-table", {"algorithm": "qlearning", "hyperparameters": {"grid_x": 500, "grid_y": 500, "time_bins": 256}}),
]
"""Learners that cannot fit: refused at submission (they used to get 202 and fail on the worker)."""


def api_attack(base: str, path: str, content_type: str, body: bytes) -> str:
    """One body-scan or learner-size request: its status and seconds."""
    started = time.monotonic()
    code = httpx.post(f"{base}{path}", content=body, headers={"content-type": content_type}, timeout=600).status_code
    return f"{code} {time.monotonic() - started:.2f}s"


def drifting_field(client: httpx.Client) -> str:
    """The Exp 1 box with one vortex drifting north at 0.5 m/s (a field that changes in time)."""
    vortices = [
        {"x": 30, "y": 30, "delta": 10, "gamma": -50},
        {"x": 70, "y": 20, "delta": 10, "gamma": 50 + float(np.random.rand()), "drift": [0, 0.5]},
    ]
    body = {"source": "lamb", "name": f"abuse-drift-{uuid.uuid4().hex[:6]}", "bounds": EXP1["bounds"], "vortices": vortices}
    response = client.post("/v1/fields", json=body)
    response.raise_for_status()
    return str(response.json()["id"])


def time_varying_attack(base: str, field: str, attack: dict[str, Any]) -> str:
    """One ``TIME_VARYING`` plan: its status and seconds (``gone`` for the client that hangs up)."""
    body = {"goal": [100, 50], "starts": [[10, 20]], **{k: v for k, v in attack.items() if k != "hang_up"}}
    started = time.monotonic()
    try:
        code = httpx.post(f"{base}/v1/fields/{field}/plan", json=body, timeout=1.0 if attack.get("hang_up") else 600).status_code
    except httpx.ReadTimeout:
        return f"gone {time.monotonic() - started:.1f}s"
    return f"{code} {time.monotonic() - started:.2f}s"


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def exp1_field(client: httpx.Client) -> str:
    """The demo's Exp 1 field with a perturbed last vortex: a new field (and planner build) each run."""
    vortices = [dict(v) for v in cast(list[dict[str, float]], EXP1["vortices"])]
    vortices[3]["gamma"] = 50 + float(np.random.rand())
    body = {**EXP1, "name": f"abuse-{uuid.uuid4().hex[:6]}", "vortices": vortices}
    response = client.post("/v1/fields", json=body)
    response.raise_for_status()
    return str(response.json()["id"])


def run(backend: str, plans: int, uploads: int, tmp: Path, time_uploads: int = 2) -> dict[str, Any]:
    with scratch_database(backend, tmp, "abuse") as url:
        return measure(url, backend, plans, uploads, tmp, time_uploads)


def time_axis_attacks(tmp: Path, pairs: int) -> list[tuple[bytes, dict[str, str]]]:
    """(file, form) of each time-axis upload: a window over the values cap, and 10,000 hourly steps (distinct files)."""
    attacks = []
    for i in range(pairs):
        long, _ = window_file(tmp / f"long-{i}-{uuid.uuid4().hex[:6]}.nc", 60, 60, 1200 + i)
        attacks.append((long.read_bytes(), {"bbox": "-46,-28,-41.1,-23.1", "time_start": "2024-01-01T00:00:00Z", "time_end": "2024-03-01T00:00:00Z"}))
        hourly, _ = window_file(tmp / f"hourly-{i}-{uuid.uuid4().hex[:6]}.nc", 4, 4, 10_000 + i)
        attacks.append((hourly.read_bytes(), {"bbox": "-46,-28,-45.75,-27.75", "time_start": "2024-01-01T00:00:00Z", "time_end": "2025-03-01T00:00:00Z"}))
    return attacks


def measure(url: str, backend: str, plans: int, uploads: int, tmp: Path, time_uploads: int = 2) -> dict[str, Any]:
    env = {"DATABASE_URL": url, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_DEMO_FIELD": "false", "FLOWROUTE_VIEWER": "false"}
    proc, base = start_server(env, tmp / f"{backend}.log")
    try:
        files = [
            write_currents(tmp / f"{backend}-{i}.nc", lon_range=(-46.0, -44.0), lat_range=(-28.0, -26.5), attrs={"title": f"{uuid.uuid4()}"}).read_bytes()
            for i in range(uploads)
        ]
        attacks = time_axis_attacks(tmp, time_uploads)
        with httpx.Client(base_url=base, timeout=1800) as client:  # one fine plan alone took 55-80 s on the shared 2-core machine
            field = exp1_field(client)
            drifting = drifting_field(client)
            time.sleep(1.0)
            rss_before = rss_mb(proc.pid)
            latencies: list[float] = []
            done = threading.Event()

            def probe() -> None:
                with httpx.Client(base_url=base, timeout=60) as p:
                    while not done.is_set():
                        started = time.perf_counter()
                        p.get("/healthz").raise_for_status()
                        latencies.append(time.perf_counter() - started)
                        time.sleep(0.02)

            def plan(step: float) -> int:
                body = {"goal": [100, 50], "starts": [[10, 20], [12, 80]], "vessel": {"step_length": step}}
                return client.post(f"/v1/fields/{field}/plan", json=body).status_code

            def upload(data: bytes, window: dict[str, str] | None = None) -> int:
                form = {"source": "netcdf", **(window or {"bbox": BOX, "time": TIME})}
                return client.post("/v1/fields", files={"file": ("c.nc", data, "application/x-netcdf")}, data=form).status_code

            prober = threading.Thread(target=probe, daemon=True)
            prober.start()
            started = time.monotonic()
            with ThreadPoolExecutor(plans + uploads + len(attacks) + len(TIME_VARYING)) as pool:
                plan_codes = pool.map(plan, STEPS[:plans])
                upload_codes = pool.map(upload, files)
                attack_codes = pool.map(lambda attack: upload(*attack), attacks)
                varying = [pool.submit(time_varying_attack, base, drifting, attack) for _, attack in TIME_VARYING]
                jobs = [("/v1/jobs", "application/json", json.dumps({"field_id": field, "goal": [100, 50], **a}).encode()) for _, a in LEARNER_SIZES]
                api = [pool.submit(api_attack, base, *attack) for attack in [a[1:] for a in BODY_SCANS] + jobs]
                codes = list(plan_codes) + list(upload_codes) + list(attack_codes)
                answers = {name: f.result() for (name, _), f in zip(TIME_VARYING, varying, strict=True)}
                api_answers = {name: f.result() for name, f in zip([b[0] for b in BODY_SCANS] + [n for n, _ in LEARNER_SIZES], api, strict=True)}
            wall = time.monotonic() - started
            time.sleep(2.0)  # the abandoned plan's work stops within a fraction of a second: its log line says when
            log_lines = (tmp / f"{backend}.log").read_text().splitlines()
            stopped = [line.split("its work ")[-1] for line in log_lines if "the client is gone" in line]
            answers["server stopped the abandoned work"] = "; ".join(stopped) or "NO"
            done.set()
            prober.join(60)
            up = proc.poll() is None
            rss_after = rss_mb(proc.pid) if up else float("nan")
        ms = np.array(latencies) * 1000
        return {
            "backend": backend,
            "wall_s": wall,
            "codes": sorted(set(codes)),
            "probes": len(ms),
            "p50": float(np.percentile(ms, 50)),
            "p99": float(np.percentile(ms, 99)),
            "max": float(ms.max()),
            "rss_before": rss_before,
            "rss_after": rss_after,
            "up": up,
            "time_varying": answers,
            "api_attacks": api_answers,
        }
    finally:
        stop(proc)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backends", nargs="+", default=["sqlite", "postgresql"])
    parser.add_argument("--plans", type=int, default=4)
    parser.add_argument("--uploads", type=int, default=8)
    parser.add_argument("--time-uploads", type=int, default=2, help="pairs of time-axis upload attacks (a window over the values cap, 10,000 steps)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for backend in args.backends:
            rows.append(run(backend, args.plans, args.uploads, Path(tmp), args.time_uploads))
    print(f"{'backend':<11} {'wall s':>7} {'answers':<12} {'probes':>6} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'RSS before':>10} {'after MB':>9} {'growth':>7}  up")
    ok = True
    for r in rows:
        growth = r["rss_after"] - r["rss_before"]
        print(
            f"{r['backend']:<11} {r['wall_s']:7.1f} {','.join(map(str, r['codes'])):<12} {r['probes']:6d} {r['p50']:7.1f} {r['p99']:7.1f} "
            f"{r['max']:7.1f} {r['rss_before']:10.0f} {r['rss_after']:9.0f} {growth:7.0f}  {r['up']}"
        )
        ok &= r["up"] and r["p99"] <= 100 and r["max"] <= 1000 and growth <= 300
    for r in rows:
        print(f"{r['backend']} time-varying plans: " + "; ".join(f"{name}: {answer}" for name, answer in r["time_varying"].items()))
        ok &= all(a.startswith(("422", "gone", "stopped")) for a in r["time_varying"].values())
    for r in rows:
        print(f"{r['backend']} body scans and learner sizes: " + "; ".join(f"{name}: {answer}" for name, answer in r["api_attacks"].items()))
        ok &= all(a.startswith("422") for a in r["api_attacks"].values())
    print(
        "targets: p99 <= 100 ms, max <= 1 s, server up, RSS growth <= 300 MB, time-varying plans refused or stopped, "
        "body scans and learner sizes 422:",
        "met" if ok else "NOT met",
    )
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    raise SystemExit(main())
