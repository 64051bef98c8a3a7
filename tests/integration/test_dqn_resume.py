"""A DQN job whose worker dies resumes from its last checkpoint on the next worker (issue 13)."""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from app.domain.algorithms.policy import load_policy
from tests.integration.conftest import FAST, Database, Process, Server, unique_field, wait_for_job

pytestmark = pytest.mark.spread

GOAL = [110, 90]
EPISODES = 100
"""The kill lands past 40 of them; the resumed attempt trains the rest."""
HYPERPARAMETERS = {"checkpoint_every_s": 0.5, "num_envs": 8, "learning_starts": 64, "batch_size": 32, "threads": 1}


def test_killed_dqn_job_resumes_from_its_checkpoint(database: Database, ray_head: str, tmp_path: Path) -> None:
    env = {**FAST, "DATABASE_URL": database.url, "RAY_ADDRESS": ray_head, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_WORKER_SLOTS": "1"}
    server = Server(env, tmp_path / "server.log")
    first = Process(["worker"], env, tmp_path / "worker-1.log")
    second = None
    try:
        with httpx.Client(base_url=server.url, timeout=60) as client:
            body = {"field_id": unique_field(client, 3.0), "goal": GOAL, "algorithm": "dqn", "episodes": EPISODES, "hyperparameters": HYPERPARAMETERS}
            job = client.post("/v1/jobs", json=body).json()
            # Progress past 40 episodes and a few checkpoint intervals: one has reached the database.
            wait_for_job(client, job["id"], {"running"}, timeout=120, check=lambda j: j["progress"]["episodes_done"] >= 40)
            first.kill()
            second = Process(["worker"], env, tmp_path / "worker-2.log")
            done = wait_for_job(client, job["id"], {"succeeded"}, timeout=240)
            # 2 attempts, or more if a loaded machine let a heartbeat go stale (FAST's 3 s window).
            assert done["attempts"] >= 2 and done["progress"]["episodes_done"] == EPISODES
            policy_file = tmp_path / "policy.npz"
            policy_file.write_bytes(client.get(f"/v1/jobs/{job['id']}/policy").content)
            assert load_policy(policy_file).meta.get("resumed", 0) >= 1
    finally:
        for p in (first, second):
            if p is not None:
                p.terminate()
        server.terminate()
