"""The CLI refuses departures and training windows outside the data it plans on (issue 17 section 4)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.conftest import SCENARIOS
from tests.unit.currents_files import write_currents

DRIFTING = str(SCENARIOS / "drifting-vortices.json")
FIRST, LAST = "2024-03-01T10:00:00Z", "2024-03-01T12:00:00Z"


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


def _gridded_scenario(tmp_path: Path) -> str:
    nc = write_currents(tmp_path / "three-hours.nc", times=("2024-03-01T10:00", "2024-03-01T11:00", "2024-03-01T12:00"))
    scenario = {
        "name": "three-hours",
        "field": {"netcdf": str(nc), "bbox": [-45.5, -27.5, -44.5, -27.0], "time": [FIRST, LAST]},
        "vessel": {"speed": 2.0},
        "goal_lonlat": [-44.7, -27.15],
        "starts_lonlat": [[-45.3, -27.15]],
    }
    path = tmp_path / "three-hours.json"
    path.write_text(json.dumps(scenario))
    return str(path)


def test_plan_refuses_a_departure_outside_the_data_and_says_the_span(tmp_path: Path) -> None:
    scenario = _gridded_scenario(tmp_path)
    run = flowroute("plan", scenario, "--departure", "2024-04-12T00:00:00Z", "--json")  # six weeks after the data
    assert run.returncode == 2, run.stderr
    (line,) = run.stderr.strip().splitlines()
    assert line.startswith("flowroute: error: departure:") and "after" in line and FIRST in line and LAST in line, line
    ok = flowroute("plan", scenario, "--departure", "2024-03-01T11:00:00Z", "--json")
    assert ok.returncode == 0, ok.stderr
    (route,) = json.loads(ok.stdout)["paths"]
    assert route["data_start"] == FIRST and route["data_end"] == LAST and route["departure"] == "2024-03-01T11:00:00Z"


def test_absurd_clocks_on_an_analytic_field_exit_2(tmp_path: Path) -> None:
    run = flowroute("plan", DRIFTING, "--start", "80,10", "--departure", "1e17", "--json")
    assert run.returncode == 2 and "departure" in run.stderr and "100 years" in run.stderr, run.stderr
    train = flowroute(
        "train", DRIFTING, "--algorithm", "qlearning", "--episodes", "5", "--departure-window", "0,1e17", "--out", str(tmp_path / "p.npz")
    )
    assert train.returncode == 2 and "departure_window" in train.stderr and "100 years" in train.stderr, train.stderr
