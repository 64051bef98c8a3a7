"""The time contracts of the ``flowroute`` CLI: departure, strategy, and a NetCDF time window."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.conftest import SCENARIOS

DRIFTING = str(SCENARIOS / "drifting-vortices.json")
GLORYS = SCENARIOS.parent.parent / "shared" / "data" / "cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


def test_plan_strategies_and_departure() -> None:
    runs = {s: flowroute("plan", DRIFTING, "--start", "80,10", "--strategy", s, "--departure", "5", "--json") for s in ("timed", "static")}
    for run in runs.values():
        assert run.returncode == 0, run.stderr
    (timed,) = json.loads(runs["timed"].stdout)["paths"]
    (static,) = json.loads(runs["static"].stdout)["paths"]
    assert timed["effort_ratio"] == 1 and timed["departure"] == 5 and timed["arrival"] == pytest.approx(5 + timed["time"], abs=1e-5)
    assert timed["beyond_data_s"] == 0  # an analytic field has no last time
    assert static["effort_ratio"] >= 1 - 1e-6 and static["effort"] >= timed["effort"] - 1e-6
    bad = flowroute("plan", DRIFTING, "--strategy", "sometimes", "--json")
    assert bad.returncode != 0 and "strategy" in bad.stderr


@pytest.mark.skipif(not GLORYS.is_file(), reason="needs ../shared/data's GLORYS file")
def test_field_import_keeps_every_step_of_a_window() -> None:
    args = ("field", "import", str(GLORYS), "--bbox=-46,-28,-44,-26", "--json")
    run = flowroute(*args, "--time", "2016-09-14T00:00:00Z", "--time-end", "2016-09-17T00:00:00Z")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["times"] == ["2016-09-14T12:00:00Z", "2016-09-15T12:00:00Z", "2016-09-16T12:00:00Z"]
    one = flowroute(*args, "--time", "2016-09-15T12:00:00Z")
    assert one.returncode == 0, one.stderr
    assert json.loads(one.stdout)["times"] == ["2016-09-15T12:00:00Z"]
