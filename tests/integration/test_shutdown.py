"""Issue 11: `serve` stops within 5 s of SIGTERM/SIGINT to its process group, gives its running job
back to the queue and leaves no Ray process behind; the viewer has its own key when keys are set."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import httpx
import pytest

from frontend.client import FlowRouteClient
from tests.integration.conftest import FAST, Database, Process, Server, unique_field, wait_for_job

pytestmark = pytest.mark.spread


def session_processes(sid: int) -> list[str]:
    """Live processes of session ``sid`` (the server and everything it started, Ray included)."""
    out = subprocess.run(["ps", "-eo", "pid=,sid=,stat=,args="], capture_output=True, text=True, check=True).stdout
    rows = [line.split(None, 3) for line in out.splitlines()]
    return [" ".join(r) for r in rows if len(r) >= 3 and r[1] == str(sid) and not r[2].startswith("Z")]


@pytest.mark.alone
@pytest.mark.parametrize(("command", "signum"), [("serve", signal.SIGINT), ("worker", signal.SIGTERM)])
def test_stops_within_5_s_of_a_group_signal_and_requeues_its_job(command: str, signum: int, tmp_path: Path) -> None:
    """Ctrl-C (SIGINT to the group) or systemd/docker (SIGTERM to the group) took 8-30 s and killed the process."""
    db = Database("sqlite", tmp_path)
    env = {**FAST, "DATABASE_URL": db.url, "FLOWROUTE_WORKER_SLOTS": "1", "FLOWROUTE_DEMO_FIELD": "false"}
    server = Server({**env, "FLOWROUTE_EMBEDDED_WORKER": str(command == "serve").lower()}, tmp_path / "server.log")
    target: Process = server if command == "serve" else Process(["worker"], env, tmp_path / "worker.log")
    try:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            field = unique_field(client, 5000 + time.time() % 1)
            body = {"field_id": field, "goal": [100, 50], "algorithm": "qlearning", "episodes": 400_000}
            job = client.post("/v1/jobs", json=body).json()
            wait_for_job(client, job["id"], {"running"}, check=lambda j: j["progress"]["episodes_done"] > 0)
        sid = target.proc.pid
        started, sent = time.monotonic(), time.strftime("%H:%M:%S")
        os.killpg(sid, signum)
        rc = target.proc.wait(30)
        took = time.monotonic() - started
        assert took <= 5.0, f"{command} took {took:.1f} s to stop (signal at {sent}): {target.log.read_text()[-1500:]}"
        assert rc == 0, f"{command} was ended by the signal (rc {rc})"
        deadline = time.monotonic() + 5
        while session_processes(sid) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert session_processes(sid) == [], "processes left behind"
        assert "released 1 job(s) on shutdown" in target.log.read_text()
        if command == "serve":
            server = Server({**env, "FLOWROUTE_EMBEDDED_WORKER": "false"}, tmp_path / "again.log")
        after = httpx.get(f"{server.url}/v1/jobs/{job['id']}").json()
        assert after["status"] == "queued" and after["attempts"] == 0, after
    finally:
        target.kill()
        server.terminate()


def test_the_viewer_has_its_own_key_when_keys_are_set(tmp_path: Path) -> None:
    db = Database("sqlite", tmp_path)
    env = {
        **FAST,
        "DATABASE_URL": db.url,
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_API_KEYS": "admin-key",
        "FLOWROUTE_VIEWER_API_KEY": "viewer-key",
    }
    server = Server(env, tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.url, timeout=60, headers={"X-API-Key": "admin-key"}) as admin:
            field = unique_field(admin, 6000 + time.time() % 1)
        viewer = FlowRouteClient(server.url, api_key="viewer-key")
        try:
            (route,) = viewer.plan(field, [100, 50], [], [[10, 20]])
            assert route["reached"]
        finally:
            viewer.close()
        anonymous = httpx.post(f"{server.url}/v1/fields/{field}/plan", json={"goal": [100, 50], "starts": [[10, 20]]})
        assert anonymous.status_code == 401
    finally:
        server.terminate()
