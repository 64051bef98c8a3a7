"""The compose file as Docker Compose itself reads it (``config`` needs no engine): the services,
the PostgreSQL healthcheck, migrations as a one-shot step the API and workers wait for, the
env wiring, scalable workers and loopback-only ports."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

pytestmark = pytest.mark.production

DOCKER = Path(__file__).resolve().parents[2] / "docker"


def compose_command() -> list[str] | None:
    """``docker compose`` (the CLI plugin), else a standalone ``docker-compose`` v2+ binary, else None."""
    docker = shutil.which("docker")
    if docker and subprocess.run([docker, "compose", "version"], capture_output=True).returncode == 0:
        return [docker, "compose"]
    standalone = shutil.which("docker-compose") or shutil.which("docker-compose", path=str(Path(sys.executable).parent))
    if standalone and "version v" in subprocess.run([standalone, "version"], capture_output=True, text=True).stdout.lower():
        return [standalone]
    return None


TOKEN = "test-ray-token"


def compose_config(*args: str, env: dict[str, str] | None = None) -> dict[str, Any]:
    command = compose_command()
    if command is None:
        pytest.skip("no Docker Compose v2 CLI (docker compose / docker-compose)")
    done = run_compose(command, *args, "config", "--format", "json", env=env)
    assert done.returncode == 0, done.stderr
    config: dict[str, Any] = json.loads(done.stdout)
    return config


def run_compose(command: list[str], *args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    """``docker compose -f docker/compose.yaml ARGS`` with RAY_AUTH_TOKEN set (unless ``env`` says otherwise)."""
    return subprocess.run(
        [*command, "-f", str(DOCKER / "compose.yaml"), *args],
        capture_output=True,
        text=True,
        timeout=60,
        env=env if env is not None else {**os.environ, "RAY_AUTH_TOKEN": TOKEN},
    )


@pytest.fixture(scope="module")
def services() -> dict[str, Any]:
    config: dict[str, Any] = compose_config()["services"]
    return config


def test_services_and_healthchecks(services: dict[str, Any]) -> None:
    assert set(services) == {"postgres", "ray-head", "migrate", "api", "worker", "viewer"}
    assert "pg_isready" in " ".join(services["postgres"]["healthcheck"]["test"])
    assert services["ray-head"]["healthcheck"]["test"][1:3] == ["ray", "health-check"]
    assert "--head" in services["ray-head"]["command"]


def test_migrations_are_a_one_shot_step_everything_waits_for(services: dict[str, Any]) -> None:
    migrate = services["migrate"]
    assert migrate["command"] == ["flowroute", "db", "upgrade"] and migrate["restart"] == "no"
    assert migrate["depends_on"]["postgres"]["condition"] == "service_healthy"
    for name in ("api", "worker"):
        assert services[name]["depends_on"]["migrate"]["condition"] == "service_completed_successfully", name
    assert services["api"]["depends_on"]["postgres"]["condition"] == "service_healthy"
    assert services["worker"]["depends_on"]["ray-head"]["condition"] == "service_healthy"
    assert services["viewer"]["depends_on"]["api"]["condition"] == "service_healthy"


def test_env_wiring(services: dict[str, Any]) -> None:
    api, worker = services["api"]["environment"], services["worker"]["environment"]
    for env in (api, worker, services["migrate"]["environment"]):
        assert env["DATABASE_URL"].startswith("postgresql+psycopg://") and "@postgres:5432/" in env["DATABASE_URL"]
    assert api["FLOWROUTE_EMBEDDED_WORKER"] == "false" and "FLOWROUTE_API_KEYS" in api
    assert worker["RAY_HEAD"] == "ray-head:6379" and worker["RAY_ADDRESS"] == "auto"
    assert services["viewer"]["environment"]["FLOWROUTE_API"] == "http://api:8000"


def test_ray_nodes_share_one_auth_token(services: dict[str, Any]) -> None:
    """Ray 2.61 refuses `ray start` without a token: the head and every worker get the same one,
    and the file refuses to configure without it rather than start a cluster that cannot form."""
    assert services["ray-head"]["environment"]["RAY_AUTH_TOKEN"] == TOKEN
    assert services["worker"]["environment"]["RAY_AUTH_TOKEN"] == TOKEN
    assert compose_config("--profile", "gpu")["services"]["worker-gpu"]["environment"]["RAY_AUTH_TOKEN"] == TOKEN
    missing = run_compose(compose_command() or [], "config", env={k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN"})
    assert missing.returncode != 0 and "RAY_AUTH_TOKEN" in missing.stderr


def test_workers_scale_and_ports_stay_on_loopback(services: dict[str, Any]) -> None:
    assert "container_name" not in services["worker"] and "ports" not in services["worker"]
    published = {name: s.get("ports", []) for name, s in services.items() if s.get("ports")}
    assert set(published) == {"api", "viewer"}
    assert all(p["host_ip"] == "127.0.0.1" for ports in published.values() for p in ports)
    scaled = run_compose(compose_command() or [], "config", "--services")
    assert "worker" in scaled.stdout.split()


def test_gpu_worker_profile_reserves_a_gpu() -> None:
    gpu = compose_config("--profile", "gpu")["services"]["worker-gpu"]
    assert gpu["build"]["dockerfile"] == "docker/Dockerfile.worker-cuda"
    device = gpu["deploy"]["resources"]["reservations"]["devices"][0]
    assert device["driver"] == "nvidia" and device["capabilities"] == ["gpu"]
    assert gpu["environment"]["RAY_NODE_GPUS"] == "1"


def test_images_install_the_pinned_cpu_torch_first() -> None:
    for name in ("Dockerfile.api", "Dockerfile.worker", "Dockerfile.viewer"):
        text = (DOCKER / name).read_text()
        torch_line = text.index("download.pytorch.org/whl/cpu")
        assert "TORCH_VERSION=2.13.0" in text and torch_line < text.index("RUN pip install ."), name
    cuda = (DOCKER / "Dockerfile.worker-cuda").read_text()
    assert "nvidia/cuda:" in cuda and "whl/cu" in cuda and cuda.index("TORCH_INDEX}") < cuda.index("RUN pip install .")
    assert subprocess.run(["sh", "-n", str(DOCKER / "worker-entrypoint.sh")]).returncode == 0
