"""Real currents over HTTP: CMEMS snapshots fetched once, NetCDF uploads, lon/lat in and out.

CMEMS: the real fetch code runs in an in-process uvicorn server (``real_fields``) with only
``copernicusmarine.open_dataset`` replaced by one that cuts a NetCDF the test wrote in
``subset()``'s structure; offline cases use the real toolbox (this machine has no network).
Uploads and training: the subprocess SQLite ``service`` of conftest, with its worker and Ray.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from tests.integration.conftest import Server, wait_for_job
from tests.integration.real_fields import BOX, TIME, currents_file, in_process_server, upload
from tests.unit.test_cmems_fetch import FakeToolbox

pyproj = pytest.importorskip("pyproj")
MERCATOR = pyproj.Proj(proj="merc", lat_ts=(BOX[1] + BOX[3]) / 2, lon_0=(BOX[0] + BOX[2]) / 2, ellps="WGS84")
"""The field frame's projection, from pyproj: the ellipsoidal Mercator true to scale at the box's centre latitude."""

CMEMS = {"source": "cmems", "bbox": BOX, "time": "2024-03-01T11:10:00Z"}


@pytest.fixture(autouse=True)
def no_credentials(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Nothing from the developer's machine: no CMEMS variables, an empty HOME."""
    for name in ("COPERNICUSMARINE_SERVICE_USERNAME", "COPERNICUSMARINE_SERVICE_PASSWORD"):
        monkeypatch.delenv(name, raising=False)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("COPERNICUSMARINE_CREDENTIALS_DIRECTORY", str(home / ".copernicusmarine"))


@pytest.fixture
def toolbox(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> FakeToolbox:
    import copernicusmarine

    store = currents_file(tmp_path / "store.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0))
    fake = FakeToolbox(store)
    monkeypatch.setattr(copernicusmarine, "open_dataset", fake)
    return fake


@contextmanager
def cmems_client(database: Any, tmp_path: Path, **settings: Any) -> Iterator[httpx.Client]:
    """An in-process server on ``database`` with ``settings``, and a client of it."""
    values = {"database_url": database.url, "cache_dir": tmp_path / "cache", **settings}
    with in_process_server(**values) as url, httpx.Client(base_url=url, timeout=60) as client:
        yield client


@pytest.fixture
def cmems(database: Any, tmp_path: Path) -> Iterator[httpx.Client]:
    """An in-process server with CMEMS credentials in its settings."""
    with cmems_client(database, tmp_path, cmems_username="alice", cmems_password="secret") as client:
        yield client


def test_cmems_snapshot_is_fetched_once(cmems: httpx.Client, toolbox: FakeToolbox, tmp_path: Path) -> None:
    first = cmems.post("/v1/fields", json=CMEMS)
    assert first.status_code == 201, first.text
    field = first.json()
    assert field["source"] == "cmems" and field["geo"] == {"lon0": -45.0, "lat0": -27.25}
    assert field["grid_shape"] == [7, 13]
    (call,) = toolbox.calls
    assert (call["username"], call["password"]) == ("alice", "secret")
    grid = cmems.get(f"/v1/fields/{field['id']}/grid").json()
    assert any(any(row) for row in grid["land"]) and not all(all(row) for row in grid["land"])

    again = cmems.post("/v1/fields", json={**CMEMS, "time": "2024-03-01T10:50:00Z"})  # the same hourly step
    assert again.status_code == 200 and again.json()["id"] == field["id"]
    # Another box on the same 1/12 degree cells: a new field from the indexed snapshot, even with the disk cache gone.
    for cached in (tmp_path / "cache").rglob("*.nc"):
        cached.unlink()
    near = cmems.post("/v1/fields", json={**CMEMS, "bbox": [-45.49, -27.45, -44.52, -27.01]})
    assert near.status_code == 201 and near.json()["id"] != field["id"]
    assert len(toolbox.calls) == 1

    planned = cmems.post(f"/v1/fields/{field['id']}/plan", json={"goal_lonlat": [-44.7, -27.1], "starts_lonlat": [[-45.4, -27.4]]})
    assert planned.status_code == 200, planned.text
    (path,) = planned.json()["paths"]
    assert path["reached"] and len(path["lonlat"]) == len(path["points"])
    assert path["start_lonlat"] == pytest.approx([-45.4, -27.4])


def test_cmems_requests_the_data_cannot_serve_name_the_field(database: Any, toolbox: FakeToolbox, tmp_path: Path) -> None:
    with cmems_client(database, tmp_path, cmems_username="alice", cmems_password="secret", max_field_cells=100) as client:
        cases = [
            ({**CMEMS, "time": "2024-03-05T00:00:00Z"}, "time"),  # the store has 2024-03-01 10..12 h only
            ({**CMEMS, "bbox": [-48.5, -27.5, -48.0, -27.0], "time": TIME}, "bbox"),  # west of the store (-47 .. -43)
            ({**CMEMS, "depth": -3}, "depth"),
            ({**CMEMS, "bbox": [-46.0, -28.0, -44.0, -26.5]}, "bbox"),  # 19 x 25 nodes, over the cap of 100
            ({"source": "cmems", "time": TIME}, "bbox"),
        ]
        for body, name in cases:
            response = client.post("/v1/fields", json=body)
            assert response.status_code == 422, (body, response.text)
            assert response.json()["detail"][0]["loc"] == ["body", name], response.json()


def test_cmems_all_land_is_a_422(database: Any, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import copernicusmarine

    land = currents_file(tmp_path / "land.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0), land_west_of=-43.0)
    monkeypatch.setattr(copernicusmarine, "open_dataset", FakeToolbox(land))
    with cmems_client(database, tmp_path, cmems_username="alice", cmems_password="secret") as client:
        response = client.post("/v1/fields", json=CMEMS)
        assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["body", "bbox"], response.text
        assert "land" in response.json()["detail"][0]["msg"]


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_cmems_without_credentials_answers_503_fast_with_what_to_set(database: Any, tmp_path: Path) -> None:
    with cmems_client(database, tmp_path) as client:
        started = time.monotonic()
        response = client.post("/v1/fields", json=CMEMS)
        assert time.monotonic() - started < 10
        assert response.status_code == 503, response.text
        detail = response.json()["detail"]
        assert detail["code"] == "cmems_credentials_missing"
        assert "COPERNICUSMARINE_SERVICE_USERNAME" in detail["message"] and "FLOWROUTE_CMEMS_USERNAME" in detail["message"]


def test_offline_cmems_answers_503_fast(tmp_path: Path) -> None:
    """The real toolbox in a real `flowroute serve` (its first import is the domain's, with retries turned down); no network here."""
    home = tmp_path / "home"
    env = {
        "DATABASE_URL": f"sqlite:///{tmp_path / 'offline.db'}",
        "FLOWROUTE_EMBEDDED_WORKER": "false",
        "FLOWROUTE_DEMO_FIELD": "false",
        "FLOWROUTE_CACHE_DIR": str(tmp_path / "cache"),
        "FLOWROUTE_CMEMS_USERNAME": "alice",
        "FLOWROUTE_CMEMS_PASSWORD": "secret",
        "HOME": str(home),
        "COPERNICUSMARINE_CREDENTIALS_DIRECTORY": str(home / ".copernicusmarine"),
    }
    server = Server(env, tmp_path / "server.log")
    try:
        started = time.monotonic()
        response = httpx.post(f"{server.url}/v1/fields", json=CMEMS, timeout=60)
        elapsed = time.monotonic() - started
        assert response.status_code == 503, response.text
        assert response.json()["detail"]["code"] == "cmems_unreachable"
        assert response.headers["Retry-After"] == "60"
        assert elapsed < 10, elapsed
    finally:
        server.terminate()


VARIANTS = {
    "subset": {},
    "nan-fill": {"fill": "nan"},
    "undeclared-fill": {"fill": "undeclared"},
    "packed-netcdf3": {"packed": True},
    "lat-lon-names": {"names": ("lat", "lon")},
    "lon-0-360": {"lon360": True},
    "descending-lat": {"descending_lat": True},
    "no-depth": {"depths": None},
}


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_upload_of_each_file_variant(client: httpx.Client, tmp_path: Path) -> None:
    ids = set()
    for name, layout in VARIANTS.items():
        data = currents_file(tmp_path / f"{name}.nc", **layout).read_bytes()
        response = upload(client, data)
        assert response.status_code in (200, 201), (name, response.text)
        field = response.json()
        assert field["source"] == "netcdf" and field["grid_shape"] == [7, 13], (name, field)
        assert field["geo"] == {"lon0": -45.0, "lat0": -27.25}
        again = upload(client, data, bbox=str(BOX), time="2024-03-01T11:00Z")  # the same file, box and time, spelled differently
        assert again.status_code == 200 and again.json()["id"] == field["id"], name
        ids.add(field["id"])
    assert len(ids) == len(VARIANTS)  # different bytes are different fields


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_bad_uploads_name_the_field(client: httpx.Client, tmp_path: Path) -> None:
    data = currents_file(tmp_path / "ok.nc").read_bytes()
    cases = [
        (upload(client, b"not a netcdf file"), "file"),
        (upload(client, data, bbox="-48,-27.5,-47,-27"), "bbox"),
        (upload(client, data, bbox="1,2,3"), "bbox"),
        (upload(client, data, time="2024-04-01T00:00Z"), "time"),
        (upload(client, data, depth="deep"), "depth"),
        (upload(client, data, colour="blue"), "colour"),
        (client.post("/v1/fields", data={"bbox": "1,2,3,4"}, files={"other": ("x", b"x")}), "other"),
    ]
    for response, name in cases:
        assert response.status_code == 422, (name, response.text)
        assert response.json()["detail"][0]["loc"] == ["body", name], response.json()


@pytest.mark.parametrize("backend", ["sqlite"], indirect=True)
def test_upload_over_the_size_cap_is_refused(database: Any, tmp_path: Path) -> None:
    with cmems_client(database, tmp_path, max_upload_bytes=64 * 1024) as client:
        response = upload(client, b"\0" * (100 * 1024))
        assert response.status_code == 422 and response.json()["detail"][0]["loc"] == ["body", "file"], response.text
        assert "FLOWROUTE_MAX_UPLOAD_BYTES" in response.json()["detail"][0]["msg"]


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_training_on_an_uploaded_field_in_lonlat(client: httpx.Client, tmp_path: Path) -> None:
    field = upload(client, currents_file(tmp_path / "train.nc").read_bytes()).json()
    island = {"type": "Polygon", "coordinates": [[[-45.15, -27.2], [-45.05, -27.2], [-45.05, -27.1], [-45.15, -27.1], [-45.15, -27.2]]]}
    job = client.post(
        "/v1/jobs",
        json={"field_id": field["id"], "goal_lonlat": [-44.7, -27.1], "obstacles": island, "algorithm": "qlearning", "episodes": 300},
    )
    assert job.status_code == 202, job.text
    # Stored in metres of the field's frame: WGS84 Mercator, true scale at the box's centre (independently, pyproj).
    x, _ = MERCATOR(-44.7, -27.1)
    assert job.json()["goal"][0] == pytest.approx(x, abs=1.0)
    wait_for_job(client, job.json()["id"], {"succeeded"})
    paths = client.post(f"/v1/jobs/{job.json()['id']}/paths", json={"starts_lonlat": [[-45.4, -27.4], [-44.6, -27.45]]})
    assert paths.status_code == 200, paths.text
    for path, start in zip(paths.json()["paths"], [[-45.4, -27.4], [-44.6, -27.45]], strict=True):
        assert len(path["lonlat"]) == len(path["points"]) >= 1
        assert path["lonlat"][0] == pytest.approx(start) and path["start_lonlat"] == pytest.approx(start)
        assert all(BOX[0] - 1e-6 <= lon <= BOX[2] + 1e-6 and BOX[1] - 1e-6 <= lat <= BOX[3] + 1e-6 for lon, lat in path["lonlat"])
    both = client.post(f"/v1/jobs/{job.json()['id']}/paths", json={"starts": [[0, 0]], "starts_lonlat": [[-45.4, -27.4]]})
    assert both.status_code == 422 and both.json()["detail"][0]["loc"] == ["body", "starts"]
    on_land = client.post(f"/v1/jobs/{job.json()['id']}/paths", json={"starts_lonlat": [[-45.0, -27.25]]})
    assert on_land.status_code == 422 and on_land.json()["detail"][0]["loc"] == ["body", "starts_lonlat", 0], on_land.text


@pytest.mark.parametrize("service", ["sqlite"], indirect=True)
def test_a_job_answers_the_defaults_it_was_given(client: httpx.Client, tmp_path: Path) -> None:
    """No step, max_steps, episodes or grid in the request: the answer shows the data-resolution defaults."""
    from app.domain.fields.netcdf import open_current_file
    from app.domain.navigation.defaults import problem_defaults

    path = currents_file(tmp_path / "defaults.nc")
    field = upload(client, path.read_bytes()).json()
    expected = problem_defaults(open_current_file(path, BOX, TIME).field)  # type: ignore[arg-type]
    job = client.post("/v1/jobs", json={"field_id": field["id"], "goal_lonlat": [-44.7, -27.1], "algorithm": "qlearning"})
    assert job.status_code == 202, job.text
    body = job.json()
    assert body["vessel"]["step_length"] == pytest.approx(expected.step_length)
    assert body["max_steps"] == expected.max_steps and body["goal_radius"] is None
    assert body["episodes"] == expected.episodes
    assert (body["hyperparameters"]["grid_x"], body["hyperparameters"]["grid_y"]) == (expected.grid_x, expected.grid_y)
    client.delete(f"/v1/jobs/{body['id']}")


def test_a_geographic_field_answers_in_lonlat_throughout(tmp_path: Path) -> None:
    """The user gave lon/lat: the field, its grid, the echoed starts and the refusals speak it back (issue 12)."""
    url = f"sqlite:///{tmp_path / 'geo.db'}"
    with in_process_server(database_url=url, cache_dir=tmp_path / "cache") as base, httpx.Client(base_url=base, timeout=60) as client:
        created = upload(client, currents_file(tmp_path / "geo.nc").read_bytes())
        assert created.status_code == 201, created.text
        field = created.json()
        assert field["bbox"] == pytest.approx(BOX) and field["time"] == TIME
        grid = client.get(f"/v1/fields/{field['id']}/grid", params={"nx": 11, "ny": 6}).json()
        assert grid["lon"] == pytest.approx(list(np.linspace(BOX[0], BOX[2], 11)), abs=1e-4)
        # Rows evenly spaced in the conformal frame's northing (the regrid's lattice), in latitude.
        rows = np.linspace(MERCATOR(BOX[0], BOX[1])[1], MERCATOR(BOX[0], BOX[3])[1], 6)
        assert grid["lat"] == pytest.approx(list(MERCATOR(np.full(6, BOX[0]), rows, inverse=True)[1]), abs=1e-4)

        plan = {"goal_lonlat": [-44.7, -27.1], "starts_lonlat": [[-45.4, -27.4], [-45.0, -27.25]]}
        refused = client.post(f"/v1/fields/{field['id']}/plan", json=plan)
        assert refused.status_code == 422
        (issue,) = refused.json()["detail"]
        assert issue["loc"] == ["body", "starts_lonlat", 1]
        assert issue["msg"].startswith("(45.0000°W, 27.2500°S) is inside an obstacle or on land"), issue["msg"]
        outside = client.post(f"/v1/fields/{field['id']}/plan", json={**plan, "starts_lonlat": [[-46.0, -27.2]]})
        assert "(46.0000°W, 27.2000°S) is outside the workspace" in outside.text

        (path,) = client.post(f"/v1/fields/{field['id']}/plan", json={**plan, "starts_lonlat": plan["starts_lonlat"][:1]}).json()["paths"]
        assert path["start_lonlat"] == pytest.approx([-45.4, -27.4]) and path["reached"]
        assert path["distance_km"] == pytest.approx(path["distance"] / 1000, rel=1e-6) and path["reason"] is None
