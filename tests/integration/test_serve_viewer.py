"""``flowroute serve`` is the README's run command: API, worker and viewer in one go."""

from __future__ import annotations

import time
from pathlib import Path

import httpx

from tests.integration.conftest import FAST, Database, Process, Server, free_port


def test_serve_starts_the_viewer_beside_the_api(tmp_path: Path) -> None:
    api_port, viewer_port = free_port(), free_port()
    env = {**FAST, "FLOWROUTE_VIEWER": "true", "FLOWROUTE_EMBEDDED_WORKER": "false", "DATABASE_URL": f"sqlite:///{tmp_path}/f.db"}
    proc = Process(["serve", "--port", str(api_port), "--viewer-port", str(viewer_port)], env, tmp_path / "serve.log")
    try:
        deadline = time.monotonic() + 90
        api_ok = viewer_ok = False
        while time.monotonic() < deadline and not (api_ok and viewer_ok):
            assert proc.proc.poll() is None, (tmp_path / "serve.log").read_text()[-2000:]
            try:
                api_ok = httpx.get(f"http://127.0.0.1:{api_port}/healthz", timeout=1).status_code == 200
                page = httpx.get(f"http://127.0.0.1:{viewer_port}/", timeout=1)
                viewer_ok = page.status_code == 200 and "<html" in page.text.lower()
            except httpx.HTTPError:
                time.sleep(0.3)
        assert api_ok and viewer_ok, (tmp_path / "serve.log").read_text()[-2000:]
        assert f"viewer on http://127.0.0.1:{viewer_port}/" in (tmp_path / "serve.log").read_text()
    finally:
        proc.terminate()
    # A clean SIGTERM shutdown also stops the viewer: its port is free again.
    try:
        httpx.get(f"http://127.0.0.1:{viewer_port}/", timeout=1)
        raise AssertionError("viewer still answering after serve stopped")
    except httpx.HTTPError:
        pass


def test_first_start_creates_the_demo_field_and_queues_its_job(database: Database, tmp_path: Path) -> None:
    """The README's first run: an empty database gets the Exp 1 field and its Q-learning job (start-up
    once failed here: the demo ran inside ``sessions.begin()`` and the job's problem ends its read early)."""
    env = {**FAST, "FLOWROUTE_DEMO_JOB": "true", "FLOWROUTE_EMBEDDED_WORKER": "false", "DATABASE_URL": database.url}
    server = Server(env, tmp_path / "serve.log")
    try:
        jobs = httpx.get(f"{server.url}/v1/jobs", timeout=10).json()["items"]
        assert [(j["algorithm"], j["status"]) for j in jobs] == [("qlearning", "queued")]
        fields = httpx.get(f"{server.url}/v1/fields", timeout=10).json()["items"]
        assert [f["name"] for f in fields] == ["paper-exp1"]
    finally:
        server.terminate()
