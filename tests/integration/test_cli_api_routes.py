"""One route, one answer: the real CLI and a real server give equal route objects (same keys, same
numbers) for the same field, goal, start and departure, GPX (each point's time) and RTZ equal from both, and
every answer and export states its provenance."""

from __future__ import annotations

import hashlib
import itertools
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path

import httpx
import numpy as np
import pytest

from app import __version__
from app.cli import main
from app.domain.export import FLOWROUTE_NS, GPX_NS, RTZ_NS
from tests.integration.real_fields import in_process_server
from tests.unit.currents_files import write_currents

BOX = [-45.5, -27.5, -44.5, -27.0]
WINDOW = ("2024-03-01T10:00:00Z", "2024-03-01T12:00:00Z")
GOAL = [-44.7, -27.1]
START = [-45.3, -27.4]
DEPARTURE = "2024-03-01T10:30:00Z"


def flowroute(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A CMEMS-structured file (three hourly snapshots, one land node) and a scenario on it."""
    folder = tmp_path_factory.mktemp("one-route")
    data = write_currents(folder / "currents.nc", land=[(-45.0, -27.25)])
    scenario = {
        "name": "one-route",
        "field": {"netcdf": data.name, "bbox": BOX, "time": list(WINDOW)},
        "vessel": {"speed": 1.0, "step_length": 3000.0},
        "goal_lonlat": GOAL,
    }
    path = folder / "scenario.json"
    path.write_text(json.dumps(scenario))
    return data, path


@pytest.fixture(scope="module")
def api(files: tuple[Path, Path], tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[httpx.Client, str]]:
    db = tmp_path_factory.mktemp("one-route-db") / "flowroute.db"
    with in_process_server(database_url=f"sqlite:///{db}") as url, httpx.Client(base_url=url, timeout=120) as client:
        form = {"source": "netcdf", "bbox": ",".join(map(str, BOX)), "time_start": WINDOW[0], "time_end": WINDOW[1]}
        made = client.post("/v1/fields", files={"file": ("currents.nc", files[0].read_bytes(), "application/x-netcdf")}, data=form)
        assert made.status_code == 201, made.text
        yield client, made.json()["id"]


def gpx_times(text: str) -> list[datetime]:
    root = ET.fromstring(text)
    return [datetime.fromisoformat(t.text or "") for t in root.iter(f"{{{GPX_NS}}}time")]


@pytest.mark.parametrize("strategy", ["timed", "static"])
def test_cli_and_api_give_equal_routes(
    files: tuple[Path, Path], api: tuple[httpx.Client, str], strategy: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """The console script as a process once (timed); its ``main`` in this process for the rest (start-up is the slow part)."""
    client, field_id = api
    body = {
        "goal_lonlat": GOAL,
        "starts_lonlat": [START],
        "vessel": {"speed": 1.0, "step_length": 3000.0},
        "departure": DEPARTURE,
        "strategy": strategy,
    }
    answer = client.post(f"/v1/fields/{field_id}/plan", json=body)
    assert answer.status_code == 200, answer.text
    (served,) = answer.json()["paths"]
    cli = ("plan", str(files[1]), f"--start={START[0]},{START[1]}", "--departure", DEPARTURE, "--strategy", strategy)
    if strategy == "timed":
        run = flowroute(*cli, "--json")
        assert run.returncode == 0, run.stderr
        output = run.stdout
    else:
        assert main([*cli, "--json"]) == 0
        output = capsys.readouterr().out
    whole, served_whole = json.loads(output), answer.json()  # the CLI's answer is the API's: units, strategy, paths, provenance
    assert list(whole) == list(served_whole) == ["units", "strategy", "paths", "provenance"]
    assert whole["units"] == served_whole["units"] and whole["strategy"] == served_whole["strategy"] == strategy
    assert whole["provenance"]["data_span"] == served_whole["provenance"]["data_span"]
    (printed,) = whole["paths"]
    assert printed.keys() == served.keys()
    assert printed == served
    # The route's own clock, checked independently: each point's time is the previous one's plus the leg's
    # ground length over the speed (the vessel's 1 m/s; the kernels' scale-aware length, so within 0.5 %).
    lonlat = np.asarray(served["lonlat"])
    legs = haversine(lonlat[:-1], lonlat[1:])
    np.testing.assert_allclose(np.diff(served["point_time"]), legs / 1.0, rtol=5e-3, atol=0.01)
    assert served["lonlat"][0] == pytest.approx(START, abs=1e-6) and served["strategy"] == strategy
    assert sum(served["step_effort"]) == pytest.approx(served["effort"], rel=1e-6)
    if strategy == "timed":  # GPX from both: the same points, each with its time, rising from the departure
        by_api = client.post(f"/v1/fields/{field_id}/plan?format=gpx", json=body)
        assert by_api.status_code == 200 and main([*cli, "--format", "gpx"]) == 0
        assert routes_only(capsys.readouterr().out) == routes_only(by_api.text)  # their provenance differs (field, request)
        times = gpx_times(by_api.text)
        assert len(times) == len(served["points"]) and times[0].isoformat() == "2024-03-01T10:30:00+00:00"
        assert all(b > a for a, b in itertools.pairwise(times))
        rtz = client.post(f"/v1/fields/{field_id}/plan?format=rtz", json=body)  # RTZ from both: one document
        assert rtz.status_code == 200 and rtz.headers["content-type"].startswith("application/vnd.cirm.rtz+xml")
        assert main([*cli, "--format", "rtz"]) == 0
        assert routes_only(capsys.readouterr().out) == routes_only(rtz.text)
        root = ET.fromstring(rtz.text)
        assert root.tag == f"{{{RTZ_NS}}}route" and root.get("version") == "1.2"
        # Provenance: the field (its file by sha256, computed here), the data's span, the request's hash, the version.
        about = answer.json()["provenance"]
        file_sha256 = hashlib.sha256(files[0].read_bytes()).hexdigest()
        assert about["field_id"] == field_id and about["source"]["sha256"] == file_sha256 and about["flowroute_version"] == __version__
        assert about["data_span"] == {"start": WINDOW[0], "end": WINDOW[1], "snapshots": 3}
        again = client.post(f"/v1/fields/{field_id}/plan?format=geojson", json=body).json()["provenance"]
        moved = client.post(f"/v1/fields/{field_id}/plan", json={**body, "starts_lonlat": [[-45.2, -27.3]]}).json()["provenance"]
        assert again == about and moved["request_sha256"] != about["request_sha256"]
        gpx_about = ET.fromstring(by_api.text).find(f"{{{GPX_NS}}}metadata/{{{GPX_NS}}}extensions/{{{FLOWROUTE_NS}}}provenance")
        rtz_about = root.find(f"{{{RTZ_NS}}}extensions/{{{RTZ_NS}}}extension/{{{FLOWROUTE_NS}}}provenance")
        assert gpx_about is not None and rtz_about is not None
        assert json.loads(gpx_about.text or "") == json.loads(rtz_about.text or "") == about
        assert main([*cli, "--format", "geojson"]) == 0
        by_cli = json.loads(capsys.readouterr().out)["provenance"]
        assert by_cli["source"]["sha256"] == file_sha256 and by_cli["source"]["file"] == "currents.nc"
        assert by_cli["data_span"] == about["data_span"] and by_cli["flowroute_version"] == __version__
        two = client.post(f"/v1/fields/{field_id}/plan?format=rtz", json={**body, "starts_lonlat": [START, [-45.2, -27.3]]})
        assert two.status_code == 422 and two.json()["detail"][0]["loc"] == ["query", "format"] and "one route" in two.text


def routes_only(text: str) -> str:
    """An XML export without its provenance (GPX's metadata extensions, RTZ's provenance extension), canonical."""
    root = ET.fromstring(text)
    for parent in root.iter():
        for child in list(parent):
            if child.find(f"{{{FLOWROUTE_NS}}}provenance") is not None:
                parent.remove(child)
    return ET.canonicalize(ET.tostring(root, encoding="unicode"), strip_text=True)


def haversine(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Great-circle metres between lon/lat rows (the WGS 84 mean radius: within 0.2 % of the ellipsoid here)."""
    lon1, lat1, lon2, lat2 = (np.deg2rad(v) for v in (a[:, 0], a[:, 1], b[:, 0], b[:, 1]))
    h = np.sin((lat2 - lat1) / 2) ** 2 + np.cos(lat1) * np.cos(lat2) * np.sin((lon2 - lon1) / 2) ** 2
    return np.asarray(2 * 6_371_008.8 * np.arcsin(np.sqrt(h)))


def test_cli_and_api_give_equal_departure_sweeps(files: tuple[Path, Path], api: tuple[httpx.Client, str], capsys: pytest.CaptureFixture[str]) -> None:
    """``flowroute departures`` and ``POST /v1/fields/{id}/departures``: the same departures, best and latest for
    the same window, step, start and deadline (the CLI in this process, one worker; the server's own pool)."""
    client, field_id = api
    # The crossing takes about 19 h, so the deadline admits the first departure but not the cheapest (the last)
    window, every, deadline = (WINDOW[0], "2024-03-01T11:00:00Z"), "PT30M", "2024-03-02T05:30:00Z"
    body = {
        "goal_lonlat": GOAL,
        "starts_lonlat": [START],
        "vessel": {"speed": 1.0, "step_length": 3000.0},
        "window": list(window),
        "every": every,
        "arrive_by": deadline,
    }
    answer = client.post(f"/v1/fields/{field_id}/departures", json=body)
    assert answer.status_code == 200, answer.text
    served = answer.json()
    cli = ("departures", str(files[1]), f"--start={START[0]},{START[1]}", "--window", ",".join(window), "--every", every)
    assert main([*cli, "--arrive-by", deadline, "--workers", "1", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [d["departure"] for d in served["departures"]] == ["2024-03-01T10:00:00Z", "2024-03-01T10:30:00Z", "2024-03-01T11:00:00Z"]
    assert list(printed) == list(served) == ["units", "departures", "best", "latest", "provenance"]
    for key in ("units", "departures", "best", "latest"):
        assert printed[key] == served[key], key
    assert printed["provenance"]["data_span"] == served["provenance"]["data_span"] == {"start": WINDOW[0], "end": WINDOW[1], "snapshots": 3}
    assert printed["provenance"]["source"]["sha256"] == served["provenance"]["source"]["sha256"] == hashlib.sha256(files[0].read_bytes()).hexdigest()
    # best: the least effort among the departures that arrive by the deadline, found here from the list itself
    arriving = [d for d in served["departures"] if d["reached"] and datetime.fromisoformat(d["arrival"]) <= datetime.fromisoformat(deadline)]
    assert arriving and served["best"] == [min(arriving, key=lambda d: d["effort"])]
    assert served["latest"] == [max(arriving, key=lambda d: datetime.fromisoformat(d["departure"]))]
    unbound = client.post(f"/v1/fields/{field_id}/departures", json={k: v for k, v in body.items() if k != "arrive_by"}).json()
    assert unbound["best"][0]["departure"] != served["best"][0]["departure"] and unbound["latest"] == []  # the deadline changed the answer
