"""The CLI on a geographic scenario: ``--start`` / ``--goal`` are lon,lat there (frame metres with ``--start-xy``),
and a bad start is exit 2 naming it in degrees."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pyproj
import pytest

from app.cli import main
from tests.unit.currents_files import write_currents

BOX = [-45.5, -27.5, -44.5, -27.0]
LAND = (-45.0, -27.25)
"""The box centre, so that a start misread as frame metres lands on it."""


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


def geographic_scenario(folder: Path) -> Path:
    """A scenario on a CMEMS-structured file (three hourly snapshots), its goal and start in lon/lat."""
    write_currents(folder / "currents.nc", land=[LAND])
    scenario = {
        "name": "geo",
        "field": {"netcdf": "currents.nc", "bbox": BOX, "time": ["2024-03-01T10:00:00Z", "2024-03-01T12:00:00Z"]},
        "vessel": {"speed": 1.0},
        "goal_lonlat": [-44.7, -27.1],
        "starts_lonlat": [[-45.3, -27.4]],
    }
    path = folder / "scenario.json"
    path.write_text(json.dumps(scenario))
    return path


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return geographic_scenario(tmp_path_factory.mktemp("geo"))


def test_lonlat_start_and_goal_land_where_given(scenario: Path) -> None:
    run = flowroute("plan", str(scenario), "--start=-45.2,-27.35", "--goal=-44.8,-27.15", "--json")
    assert run.returncode == 0, run.stderr
    (route,) = json.loads(run.stdout)["paths"]
    assert route["reached"] and route["lonlat"][0] == pytest.approx([-45.2, -27.35], abs=1e-6)
    assert route["start_lonlat"] == pytest.approx([-45.2, -27.35], abs=1e-6)
    # The frame: WGS 84 Mercator true at the box centre, origin there (independently, with PROJ).
    merc = pyproj.Proj(f"+proj=merc +lat_ts={(BOX[1] + BOX[3]) / 2} +lon_0={(BOX[0] + BOX[2]) / 2} +ellps=WGS84")
    origin = merc((BOX[0] + BOX[2]) / 2, (BOX[1] + BOX[3]) / 2)
    x, y = merc(-45.2, -27.35)
    assert route["points"][0] == pytest.approx([x - origin[0], y - origin[1]], abs=0.01)
    gx, gy = merc(-44.8, -27.15)
    end = route["points"][-1]
    assert abs(end[0] - (gx - origin[0])) < 2000 and abs(end[1] - (gy - origin[1])) < 2000  # within the goal radius


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--start=-43.5,-26.5",), "start: (43.5000°W, 26.5000°S) is outside the workspace"),
        (("--start=-45.0,-27.25",), "start: (45.0000°W, 27.2500°S) is inside an obstacle or on land"),
        (("--start-xy=0,0",), "start: (45.0000°W, 27.2500°S) is inside an obstacle or on land"),
        (("--goal=-46.5,-27.2",), "goal: (46.5000°W, 27.2000°S) is outside the workspace"),
    ],
)
def test_bad_start_is_exit_2_in_degrees(scenario: Path, args: tuple[str, ...], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The console script's own ``main`` in this process (the subprocess start-up is the slow part)."""
    code = main(["plan", str(scenario), *args, "--json"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and message in lines[0], lines
