"""The ``flowroute`` console script end to end, as a user runs it (subprocesses, tiny budgets)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import SCENARIOS

EXP1 = str(SCENARIOS / "paper-exp1.json")
EXP2 = str(SCENARIOS / "paper-exp2.json")


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def qpolicy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cli") / "q.npz"
    run = flowroute("train", EXP2, "--algorithm", "qlearning", "--episodes", "1500", "--seed", "3", "--out", str(out))
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    for key in ("algorithm", "reward", "episodes", "seed", "wall_seconds", "env_steps", "final_return", "goal_rate"):
        assert key in summary
    assert summary["algorithm"] == "qlearning" and summary["episodes"] == 1500 and summary["seed"] == 3
    assert summary["env_steps"] > 1500
    assert "ep" in run.stderr  # the progress bar
    return out


def test_route_json(qpolicy: Path) -> None:
    run = flowroute("route", str(qpolicy), "--scenario", EXP2, "--json")
    assert run.returncode == 0, run.stderr
    routes = json.loads(run.stdout)["paths"]
    assert [r["start"] for r in routes] == [[10, 20], [12, 80], [20, 85], [80, 10]]
    for r in routes:
        assert set(r) >= {"start", "reached", "steps", "effort", "time", "distance", "points", "effort_ratio"}
        assert r["points"][0] == r["start"] and len(r["points"]) == r["steps"] + 1
        if r["reached"]:
            assert r["effort_ratio"] >= 0.98  # cannot beat the planner (beyond lattice error)


def test_route_from_given_starts(qpolicy: Path) -> None:
    run = flowroute("route", str(qpolicy), "--scenario", EXP2, "--start", "50,20", "--start", "100,30", "--json")
    assert run.returncode == 0, run.stderr
    assert [r["start"] for r in json.loads(run.stdout)["paths"]] == [[50, 20], [100, 30]]


def test_plan_json() -> None:
    run = flowroute("plan", EXP1, "--start", "10,20", "--json")
    assert run.returncode == 0, run.stderr
    (route,) = json.loads(run.stdout)["paths"]
    assert route["reached"] and route["effort_ratio"] == 1
    assert 48 < route["effort"] < 54  # calibration: 52.9 to the goal point, a bit less to the goal disc
    # The lattice it searched: a sixth of the 3 m step on the paper's 120 x 100 m box.
    assert route["lattice"] == {"cell_m": 0.5, "cell_per_step": 0.1667, "nodes": 241 * 201, "headings": 32, "coarsened": False}


def test_evaluate_on_perturbed_field(qpolicy: Path) -> None:
    run = flowroute("evaluate", str(qpolicy), "--scenario", EXP2, "--move-vortex", "4", "--percent", "30", "--json")
    assert run.returncode == 0, run.stderr
    assert len(json.loads(run.stdout)["paths"]) == 4


def test_experiment_prints_the_tables() -> None:
    run = flowroute(
        "experiment", EXP1, "--algorithms", "qlearning", "sarsa", "--rewards", "energy", "lan", "--seeds", "2", "--episodes", "300"
    )
    assert run.returncode == 0, run.stderr
    out = run.stdout
    assert "planner" in out and "reward `energy`" in out and "reward `lan`" in out
    assert out.count("| qlearning | ") == 4 and "95% CI" in out  # two route rows, two statistics rows


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("train", EXP1, "--algorithm", "ppo", "--out", "/tmp/x.npz"), "algorithm: unknown algorithm 'ppo'"),
        (("train", EXP1, "--algorithm", "dqn", "--reward", "speed", "--out", "/tmp/x.npz"), "reward: unknown reward"),
        (("plan", EXP2, "--start", "35,45"), "start: (35, 45) is inside an obstacle"),
        (("plan", EXP2, "--start", "130,45"), "start: (130, 45) is outside the workspace"),
        (("plan", "/nonexistent.json"), "scenario: cannot read"),
    ],
)
def test_bad_input_is_one_line_and_nonzero(args: tuple[str, ...], message: str) -> None:
    run = flowroute(*args)
    assert run.returncode != 0
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]


def test_malformed_scenario(tmp_path: Path) -> None:
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({"bounds": {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}, "vortices": [], "goal": [5]}))
    run = flowroute("plan", str(bad))
    assert run.returncode == 2 and "scenario.goal" in run.stderr


def test_policy_for_another_workspace_is_refused(qpolicy: Path, tmp_path: Path) -> None:
    data = json.loads(Path(EXP1).read_text())
    data["bounds"]["x_max"] = 130
    other = tmp_path / "other.json"
    other.write_text(json.dumps(data))
    run = flowroute("route", str(qpolicy), "--scenario", str(other))
    assert run.returncode == 2 and "policy: trained on bounds" in run.stderr
