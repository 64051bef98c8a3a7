"""Issue 11: a hostile or careless client cannot crash, freeze or exhaust the service, on either database.

One `flowroute serve` per backend for the module (no embedded worker: none of these need
training), driven over HTTP. Each test is a reproduction of one attack from the issue and
failed on the code before the fix.
"""

from __future__ import annotations

import http.client
import json
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import httpx
import netCDF4
import numpy as np
import pytest

from tests.integration.conftest import BACKENDS, FAST, Database, Server, postgres_available, unique_field
from tests.integration.real_fields import BOX, TIME, currents_file, upload


@pytest.fixture(scope="module", params=BACKENDS)
def server(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    if request.param == "postgresql" and not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    tmp = tmp_path_factory.mktemp(f"hardening-{request.param}")
    db = Database(str(request.param), tmp)
    env = {**FAST, "DATABASE_URL": db.url, "FLOWROUTE_EMBEDDED_WORKER": "false", "FLOWROUTE_DEMO_FIELD": "false"}
    srv = Server(env, tmp / "server.log")
    srv.database_url = db.url  # type: ignore[attr-defined]
    try:
        yield srv
    finally:
        srv.terminate()
        db.drop()


@pytest.fixture
def api(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=120) as c:
        yield c


def alive(server: Server) -> None:
    assert server.proc.poll() is None, f"the server died: {server.log.read_text()[-3000:]}"
    assert httpx.get(f"{server.url}/healthz", timeout=10).status_code == 200


def loc(response: httpx.Response) -> list[Any]:
    assert response.status_code == 422, response.text
    return list(response.json()["detail"][0]["loc"])


def test_an_idle_keep_alive_connection_outlives_a_client_pool_expiry(server: Server) -> None:
    """A connection idle for 6 s still answers: the server keeps it open longer than httpx's pool
    keeps it (5 s), so a client never sends on a connection the server is closing (uvicorn's
    default of 5 s raced the soak's clients: 'Server disconnected without sending a response')."""
    connection = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    try:
        for idle in (0.0, 6.0):
            time.sleep(idle)
            connection.request("GET", "/healthz")
            response = connection.getresponse()  # RemoteDisconnected if the server closed the idle connection
            assert response.status == 200 and response.read()
            if idle == 0.0:
                first = connection.sock
        assert connection.sock is first  # the same connection, not a new one
    finally:
        connection.close()


# -- 1. crash: NetCDF/HDF5 behind one process-wide lock -------------------------------------


def test_concurrent_netcdf4_uploads_keep_the_server_up(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    """Four netCDF-4 uploads at once killed `serve` on PostgreSQL (HDF5 is not thread-safe)."""
    files = [currents_file(tmp_path / f"c{i}.nc", attrs={"title": f"upload {i} {time.time()}"}).read_bytes() for i in range(8)]
    assert all(data[:4] == b"\x89HDF" for data in files)  # netCDF-4, what subset() writes
    with ThreadPoolExecutor(len(files)) as pool:
        answers = list(pool.map(lambda data: upload(api, data), files))
    assert [a.status_code for a in answers] == [201] * len(files), [a.text for a in answers if a.status_code != 201]
    # The first load of each stored field from its bytes, concurrently too (/grid and /plan).
    ids = [a.json()["id"] for a in answers]
    with ThreadPoolExecutor(len(ids)) as pool:
        grids = list(pool.map(lambda i: api.get(f"/v1/fields/{i}/grid"), ids))
    assert all(g.status_code == 200 for g in grids)
    alive(server)


def test_damaged_netcdf_files_are_422s(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    """Truncated netCDF-3, bad time units, 10^7 declared longitudes, an uneven axis: 422 naming file, never 500."""
    packed = currents_file(tmp_path / "packed.nc", packed=True).read_bytes()
    truncated = packed[: len(packed) // 2]

    bad_units = tmp_path / "units.nc"
    with netCDF4.Dataset(bad_units, "w", format="NETCDF3_CLASSIC") as nc:
        for name, n in (("time", 1), ("latitude", 4), ("longitude", 4)):
            nc.createDimension(name, n)
        nc.createVariable("time", "f8", ("time",)).setncatts({"units": "fortnights since the flood", "standard_name": "time"})
        nc["time"][:] = [1.0]
        _axes(nc, np.linspace(-27.5, -27.0, 4), np.linspace(-45.5, -44.5, 4))
        for name in ("uo", "vo"):
            nc.createVariable(name, "f4", ("time", "latitude", "longitude"))[:] = 0.1

    huge = tmp_path / "huge.nc"
    with netCDF4.Dataset(huge, "w", format="NETCDF4") as nc:
        nc.createDimension("latitude", 4)
        nc.createDimension("longitude", 10_000_000)
        nc.createVariable("latitude", "f4", ("latitude",)).setncatts({"units": "degrees_north"})
        nc.createVariable("longitude", "f4", ("longitude",), zlib=True, chunksizes=(100_000,)).setncatts({"units": "degrees_east"})
        for name in ("uo", "vo"):
            nc.createVariable(name, "f4", ("latitude", "longitude"), zlib=True, chunksizes=(1, 100_000))
    assert huge.stat().st_size < 200_000

    uneven = tmp_path / "uneven.nc"
    lon = np.concatenate([[-45.5], -45.0 + np.arange(500) * 1e-6, [-44.5]])
    with netCDF4.Dataset(uneven, "w", format="NETCDF3_CLASSIC") as nc:
        nc.createDimension("latitude", 4)
        nc.createDimension("longitude", lon.size)
        _axes(nc, np.linspace(-27.5, -27.0, 4), lon)
        for name in ("uo", "vo"):
            nc.createVariable(name, "f4", ("latitude", "longitude"))[:] = 0.1

    for data in (truncated, bad_units.read_bytes(), huge.read_bytes(), uneven.read_bytes()):
        response = upload(api, data)
        assert response.status_code == 422, response.text[:500]
        assert loc(response) == ["body", "file"], response.text
    alive(server)


def _axes(nc: Any, lat: np.ndarray, lon: np.ndarray) -> None:
    nc.createVariable("latitude", "f8", ("latitude",)).setncatts({"units": "degrees_north", "standard_name": "latitude"})
    nc["latitude"][:] = lat
    nc.createVariable("longitude", "f8", ("longitude",)).setncatts({"units": "degrees_east", "standard_name": "longitude"})
    nc["longitude"][:] = lon


# -- 2. freeze: kernels without the GIL, work estimated before it starts ---------------------


@pytest.mark.alone
def test_healthz_answers_during_a_heavy_plan(server: Server, api: httpx.Client) -> None:
    """A fine-step /plan (seconds of lattice search) ran holding the GIL and froze /healthz."""
    field = unique_field(api, 1000 + time.time() % 1)
    body = {"goal": [100, 50], "starts": [[10, 20]], "vessel": {"step_length": 0.5}}
    answer: list[httpx.Response] = []
    thread = threading.Thread(target=lambda: answer.append(api.post(f"/v1/fields/{field}/plan", json=body)))
    thread.start()
    time.sleep(0.5)
    worst = 0.0
    with httpx.Client(base_url=server.url, timeout=60) as probe:
        while thread.is_alive():
            started = time.monotonic()
            assert probe.get("/healthz").status_code == 200
            worst = max(worst, time.monotonic() - started)
            time.sleep(0.05)
    thread.join()
    assert answer[0].status_code == 200, answer[0].text
    assert worst < 1.0, f"/healthz took {worst:.2f} s during the plan"


def test_too_heavy_requests_are_refused_naming_the_knob(server: Server, api: httpx.Client) -> None:
    field = unique_field(api, 2000 + time.time() % 1)
    fine = api.post(f"/v1/fields/{field}/plan", json={"goal": [100, 50], "starts": [[10, 20]], "vessel": {"step_length": 0.05}})
    assert loc(fine) == ["body", "vessel", "step_length"] and "FLOWROUTE_MAX_PLAN_WORK" in fine.text
    long = api.post(f"/v1/fields/{field}/plan", json={"goal": [100, 50], "starts": [[10, 20]] * 40, "max_steps": 100_000})
    assert loc(long) == ["body", "max_steps"] and "FLOWROUTE_MAX_ROUTE_POINTS" in long.text


# -- 3. size bombs -------------------------------------------------------------------------


def test_elongated_and_infinite_bounds_are_422s(server: Server, api: httpx.Client) -> None:
    vortex = [{"x": 5, "y": 0.5, "delta": 1, "gamma": 1}]
    for bounds in ({"x_min": 0, "x_max": 1e5, "y_min": 0, "y_max": 1}, {"x_min": -1e308, "x_max": 1e308, "y_min": -1e308, "y_max": 1e308}):
        response = api.post("/v1/fields", json={"source": "lamb", "bounds": bounds, "vortices": vortex})
        assert loc(response) == ["body", "bounds"], response.text
    alive(server)


# -- 4. geography: one GeoJSON adapter -----------------------------------------------------


def test_geojson_island_in_0_360_longitudes_blocks_and_outside_polygons_are_422s(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    data = currents_file(tmp_path / "geo.nc", attrs={"title": f"geo {time.time()}"}, land=[]).read_bytes()
    created = upload(api, data)
    assert created.status_code == 201, created.text
    field = created.json()["id"]
    island = [[-45.1, -27.35], [-44.9, -27.35], [-44.9, -27.15], [-45.1, -27.15], [-45.1, -27.35]]
    trip = {"goal_lonlat": [-44.6, -27.25], "starts_lonlat": [[-45.4, -27.25]]}

    def plan(ring: list[list[float]]) -> httpx.Response:
        return api.post(f"/v1/fields/{field}/plan", json={**trip, "obstacles": {"type": "Polygon", "coordinates": [ring]}})

    blocked = plan([[lon + 360.0, lat] for lon, lat in island])
    assert blocked.status_code == 200, blocked.text
    (path,) = blocked.json()["paths"]
    assert path["reached"]
    inside = [p for p in path["lonlat"] if -45.1 < p[0] < -44.9 and -27.35 < p[1] < -27.15]
    assert not inside, f"the route crosses the island: {inside[:3]}"
    outside = plan([[lon + 10.0, lat] for lon, lat in island])
    assert loc(outside) == ["body", "obstacles", "coordinates", 0], outside.text
    huge = api.post(f"/v1/fields/{field}/plan", json={"goal": [100, 50], "starts": [[10, 20]], "obstacles": [[[-1e9, 40], [1e9, 40], [1e9, 41], [-1e9, 41]]]})
    assert huge.status_code in (200, 422), huge.text
    alive(server)


# -- 5. 500s that are 4xx ------------------------------------------------------------------


def test_deep_json_nul_bytes_and_long_names_are_422s(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    headers = {"content-type": "application/json"}
    deep = api.post("/v1/fields", content=b"[" * 50_000 + b"]" * 50_000, headers=headers)
    assert loc(deep) == ["body"]
    field = unique_field(api, 3000 + time.time() % 1)
    nested: Any = [[0, 0], [1, 0], [1, 1]]
    for _ in range(900):
        nested = [nested]
    obstacles = api.post(f"/v1/fields/{field}/plan", content=json.dumps({"goal": [100, 50], "starts": [[10, 20]], "obstacles": nested}), headers=headers)
    assert obstacles.status_code == 422, obstacles.text
    assert api.get("/v1/fields/abc%00def").status_code == 422
    assert api.get("/v1/jobs", params={"field_id": "a\x00b"}).status_code == 422
    named = api.post("/v1/fields", json={"source": "lamb", "name": "x\x00y", "bounds": {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}, "vortices": []})
    assert named.status_code == 422, named.text
    long_name = upload(api, currents_file(tmp_path / "n.nc", attrs={"title": f"n {time.time()}"}).read_bytes(), name="n" * 300)
    assert loc(long_name) == ["body", "name"]
    alive(server)


def test_huge_hyperparameter_is_a_422(server: Server, api: httpx.Client) -> None:
    field = unique_field(api, 4000 + time.time() % 1)
    body = {"field_id": field, "goal": [100, 50], "algorithm": "dqn", "episodes": 10, "hyperparameters": {"hidden": 10**400}}
    response = api.post("/v1/jobs", content=json.dumps(body), headers={"content-type": "application/json"})
    assert loc(response)[:2] == ["body", "hyperparameters"], response.text


def test_a_corrupt_stored_policy_and_an_absurd_speed_are_4xx(server: Server, api: httpx.Client) -> None:
    from sqlalchemy import update

    from app.storage.db import make_engine, make_session_factory
    from app.storage.models import Blob, JobRecord, utcnow

    field = unique_field(api, 7000 + time.time() % 1)
    fast = api.post(f"/v1/fields/{field}/plan", json={"goal": [100, 50], "starts": [[10, 20]], "vessel": {"speed": 1e200}}, params={"format": "geojson"})
    assert loc(fast) == ["body", "vessel", "speed"], fast.text
    job = api.post("/v1/jobs", json={"field_id": field, "goal": [100, 50], "algorithm": "qlearning", "episodes": 10})
    assert job.status_code == 202, job.text
    engine = make_engine(server.database_url)  # type: ignore[attr-defined]
    try:
        with make_session_factory(engine).begin() as session:
            session.add(Blob(id="corrupt" + job.json()["id"][:20], kind="policy", content_type="application/octet-stream", size=9, data=b"PK\x03\x04junk"))
            session.flush()
            session.execute(
                update(JobRecord)
                .where(JobRecord.id == job.json()["id"])
                .values(status="succeeded", worker_id="test", finished_at=utcnow(), policy_blob_id="corrupt" + job.json()["id"][:20])
            )
    finally:
        engine.dispose()
    paths = api.post(f"/v1/jobs/{job.json()['id']}/paths", json={"starts": [[10, 20]]})
    assert paths.status_code == 409, paths.text
    assert "policy" in paths.json()["detail"]


# -- 9. the job lifecycle: a batch is cancelled as a whole ----------------------------------


@pytest.mark.alone
def test_delete_batch_cancels_all_its_jobs_at_once(server: Server, api: httpx.Client) -> None:
    """Cancelling 20 jobs one by one took 12.9 s, and the worker started most of them meanwhile."""
    field = unique_field(api, 8000 + time.time() % 1)
    body = {"field_id": field, "goal": [100, 50], "algorithms": ["qlearning", "sarsa"], "seeds": 10, "episodes": 100}
    batch = api.post("/v1/batches", json=body)
    assert batch.status_code == 202, batch.text
    started = time.monotonic()
    cancelled = api.delete(f"/v1/batches/{batch.json()['id']}")
    assert cancelled.status_code == 200, cancelled.text
    assert time.monotonic() - started < 5
    report = cancelled.json()
    assert report["counts"] == {"cancelled": 20} and report["status"] == "cancelled", report["counts"]
    assert api.delete("/v1/batches/nope").status_code == 404


# -- 6. content types ----------------------------------------------------------------------


def test_writes_take_json_and_multipart_only_where_files_go(server: Server, api: httpx.Client) -> None:
    body = json.dumps({"source": "lamb", "bounds": {"x_min": 0, "x_max": 10, "y_min": 0, "y_max": 10}, "vortices": []})
    plain = api.post("/v1/fields", content=body, headers={"content-type": "text/plain"})
    assert plain.status_code == 415, plain.text
    form = api.post("/v1/jobs", files={"file": ("a.nc", b"x")})
    assert form.status_code == 415, form.text
    big = api.post("/v1/jobs", files={"file": ("a.nc", b"x" * 3 * 1024 * 1024)})  # over the JSON cap, under the upload cap
    assert big.status_code == 422 and big.json()["detail"][0]["type"] == "too_large", big.text
    assert api.post("/v1/fields", content=body, headers={"content-type": "application/json; charset=utf-8"}).status_code in (200, 201)


def test_upload_then_plan_with_lonlat(server: Server, api: httpx.Client, tmp_path: Path) -> None:
    """A sanity check that the guarded import still serves a normal upload end to end."""
    data = currents_file(tmp_path / "ok.nc", attrs={"title": f"ok {time.time()}"}).read_bytes()
    created = upload(api, data)
    assert created.status_code == 201, created.text
    planned = api.post(f"/v1/fields/{created.json()['id']}/plan", json={"goal_lonlat": [BOX[2] - 0.2, BOX[3] - 0.1], "starts_lonlat": [[BOX[0] + 0.1, BOX[1] + 0.1]]})
    assert planned.status_code == 200, planned.text
    assert TIME


# -- 10. a job and its inline field are one transaction -------------------------------------


def exp1_variant(tag: float) -> dict[str, Any]:
    return {
        "source": "lamb",
        "name": f"inline-{tag}",
        "bounds": {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100},
        "vortices": [{"x": 30, "y": 30, "delta": 10, "gamma": -50}, {"x": 70, "y": 70, "delta": 10, "gamma": 50 + tag}],
    }


def test_a_refused_job_or_batch_stores_no_inline_field(server: Server, api: httpx.Client) -> None:
    """Resolving the problem committed to end its read, so the inline field was stored before the job
    was validated: a 422 (here a goal outside the field) left a field without its job."""
    for path, algorithm in (("/v1/jobs", {"algorithm": "qlearning"}), ("/v1/batches", {"algorithms": ["qlearning"], "seeds": 1})):
        field = exp1_variant(9000 + time.time() % 1)
        refused = api.post(path, json={"field": field, "goal": [500, 50], "episodes": 10, **algorithm})
        assert loc(refused) == ["body", "goal"], refused.text
        assert api.post("/v1/fields", json=field).status_code == 201, f"{path}: the refused request stored its inline field"
    field = exp1_variant(9100 + time.time() % 1)
    job = api.post("/v1/jobs", json={"field": field, "goal": [100, 50], "episodes": 10, "algorithm": "qlearning"})
    assert job.status_code == 202, job.text
    again = api.post("/v1/fields", json=field)
    assert again.status_code == 200 and again.json()["id"] == job.json()["field_id"], again.text


def test_a_database_with_the_demo_field_but_no_job_gets_the_job(database: Database, tmp_path: Path) -> None:
    """A start with the demo job off (or one that failed between the field and its job) left the demo
    field without its job, and every later start kept it so: only a newly created field got a job."""
    env = {**FAST, "FLOWROUTE_EMBEDDED_WORKER": "false", "DATABASE_URL": database.url}
    for demo_job, jobs in (("false", []), ("true", [("qlearning", "queued")]), ("true", [("qlearning", "queued")])):
        server = Server({**env, "FLOWROUTE_DEMO_JOB": demo_job}, tmp_path / "serve.log")
        try:
            listed = httpx.get(f"{server.url}/v1/jobs", timeout=10).json()["items"]
            assert [(j["algorithm"], j["status"]) for j in listed] == jobs, (demo_job, listed)
            fields = httpx.get(f"{server.url}/v1/fields", timeout=10).json()["items"]
            assert [f["name"] for f in fields] == ["paper-exp1"]
            assert {j["field_id"] for j in listed} <= {fields[0]["id"]}
        finally:
            server.terminate()


# -- 11. no answer carries a bare Infinity or NaN: what can overflow is refused -------------


def strict_json(text: str) -> Any:
    """JSON as the standard has it: a bare Infinity or NaN is an error, not a number."""

    def refuse(constant: str) -> None:
        raise AssertionError(f"the answer carries a bare {constant}")

    return json.loads(text, parse_constant=refuse)


def test_overflowing_flows_and_vessels_are_422s_not_infinite_answers(server: Server, api: httpx.Client) -> None:
    """A vortex of gamma 1e300 was stored (v_fm 1e298 m/s) and planned on as "no free route"; a
    vessel speed of 1e-310 m/s gave a 0-step route, 1e-30 an effort of 5e30; a step of 1e-300 m was a 500."""
    bounds = {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100}
    wild = {"source": "lamb", "bounds": bounds, "vortices": [{"x": 30, "y": 30, "delta": 10, "gamma": 1e300}]}
    assert loc(api.post("/v1/fields", json=wild)) == ["body", "vortices"]
    inline = api.post("/v1/jobs", json={"field": wild, "goal": [100, 50], "algorithm": "qlearning", "episodes": 10})
    assert loc(inline) == ["body", "field", "vortices"], inline.text
    field = unique_field(api, 9200 + time.time() % 1)
    plan = {"goal": [100, 50], "starts": [[10, 20]]}
    for vessel, where in (({"speed": 1e-310}, "speed"), ({"speed": 1e-30}, "speed"), ({"speed": 1, "step_length": 1e-300}, "step_length")):
        refused = api.post(f"/v1/fields/{field}/plan", json={**plan, "vessel": vessel}, params={"format": "geojson"})
        assert loc(refused) == ["body", "vessel", where], (vessel, refused.text)
    for fmt in ("json", "geojson"):
        answer = api.post(f"/v1/fields/{field}/plan", json={**plan, "vessel": {"speed": 1000}}, params={"format": fmt})
        assert answer.status_code == 200, answer.text
        document = strict_json(answer.text)
        efforts = [p["effort"] for p in document["paths"]] if fmt == "json" else [f["properties"]["effort"] for f in document["features"]]
        assert all(np.isfinite(efforts)) and max(efforts) > 0, efforts
