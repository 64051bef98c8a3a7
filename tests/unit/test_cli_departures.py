"""``flowroute departures``: the best departure in a window, through the real CLI (issue 17 section 2).

Each route's effort is re-integrated here from its points with the Lamb formula written out
(SPEC 1: the squared through-water speed at each sample's own time), so the sweep's numbers,
its ``best`` and its ``latest`` are checked against a computation that is not the product's.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys

import numpy as np
import pytest

SCENARIO = {
    "name": "tiny-drift",
    "bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 40},
    "vortices": [{"x": 30, "y": 0, "delta": 8, "gamma": 150, "drift": [0.0, 0.5]}],
    "goal": [55, 20],
    "starts": [[5, 20], [5, 30]],
    "vessel": {"speed": 1.0, "step_length": 3.0},
    "max_steps": 60,
}
"""One vortex drifting north across the starts' line to the goal: the best departure moves with it."""
ARRIVE_BY = 62.0


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


def flow(points: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The drifting Lamb vortex of ``SCENARIO`` at ``points`` (n, 2) and times ``t`` (n,)."""
    (v,) = SCENARIO["vortices"]
    dx = points[:, 0] - (v["x"] + v["drift"][0] * t)
    dy = points[:, 1] - (v["y"] + v["drift"][1] * t)
    r2 = dx * dx + dy * dy
    factor = v["gamma"] * (1 - np.exp(-r2 / v["delta"] ** 2)) / (2 * np.pi * r2)
    return np.column_stack([-factor * dy, factor * dx])


def effort_and_need(points: list[list[float]], departure: float, speed: float = 1.0, samples: int = 64) -> tuple[float, float]:
    """SPEC 1's effort (midpoint rule) and the largest through-water speed of a polyline sailed at ``speed``."""
    p = np.asarray(points, dtype=np.float64)
    effort, need, t = 0.0, 0.0, departure
    for a, b in itertools.pairwise(p):
        length = float(np.hypot(*(b - a)))
        dt = length / speed
        f = (np.arange(samples) + 0.5) / samples
        still = speed * (b - a) / length - flow(a + f[:, None] * (b - a), t + f * dt)
        sq = (still**2).sum(axis=1)
        effort += float(sq.mean() * dt)
        need = max(need, float(np.sqrt(sq.max())))
        t += dt
    return effort, need


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> str:
    path = tmp_path_factory.mktemp("departures") / "tiny-drift.json"
    path.write_text(json.dumps(SCENARIO))
    return str(path)


def test_the_sweep_finds_the_best_and_latest_departures(scenario: str) -> None:
    run = flowroute("departures", scenario, "--window", "0,40", "--every", "PT10S", "--arrive-by", str(ARRIVE_BY), "--json")
    assert run.returncode == 0, run.stderr
    answer = json.loads(run.stdout)
    entries = answer["departures"]
    assert [(e["start"], e["departure"]) for e in entries] == [(s, float(d)) for s in ([5.0, 20.0], [5.0, 30.0]) for d in range(0, 41, 10)]
    for e in entries:
        assert e["arrival"] == pytest.approx(e["departure"] + e["time"], abs=1e-5)
        assert e["lattice"]["headings"] == 32 and e["lattice"]["cell_per_step"] == pytest.approx(1 / 6, abs=1e-4)  # issue 19
        if e["reached"]:
            assert e["arrival"] <= ARRIVE_BY + 1e-6 and e["points"][-1] == [55.0, 20.0]
            effort, need = effort_and_need(e["points"], e["departure"])
            assert e["effort"] == pytest.approx(effort, rel=5e-3)
            assert e["max_through_water_speed"] == pytest.approx(need, rel=2e-2)
    efforts = {(tuple(e["start"]), e["departure"]): e["effort"] for e in entries}
    assert len(set(efforts.values())) > 2, "every departure costs the same: the sweep ignores time"
    for i, start in enumerate(([5.0, 20.0], [5.0, 30.0])):
        mine = [e for e in entries if e["start"] == start and e["reached"]]
        assert mine, "no departure arrives by the deadline"
        assert answer["best"][i] == min(mine, key=lambda e: e["effort"])
        assert answer["latest"][i] == max(mine, key=lambda e: e["departure"])
    late = [e for e in entries if e["departure"] == 40.0]
    assert not any(e["reached"] for e in late), "leaving at 40 s cannot arrive by 62 s over 50 m at 1 m/s"


def test_bad_windows_exit_2_naming_the_field(scenario: str) -> None:
    for args, field in ((("--window", "0,40", "--every", "PT0.01S"), "every"), (("--window", "0,1e17", "--every", "P1D"), "window")):
        run = flowroute("departures", scenario, *args, "--json")
        assert run.returncode == 2 and run.stderr.startswith(f"flowroute: error: {field}:"), run.stderr
