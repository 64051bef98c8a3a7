"""Time over HTTP: an uploaded window lists its times; /plan takes a departure and a strategy;
drifting Lamb fields, CMEMS windows, DQN jobs in a departure window, job paths at a departure
with a chosen reference strategy.

The drift and job tests run on the long-lived ``service`` of conftest (a real `flowroute serve`
with its worker and Ray, SQLite and PostgreSQL); the CMEMS ones on an in-process server of
each backend with only ``copernicusmarine.open_dataset`` replaced (see test_real_fields_api).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from app.domain.algorithms.policy import NetworkPolicy, policy_from_bytes
from tests.conftest import SCENARIOS
from tests.integration.conftest import wait_for_job
from tests.integration.real_fields import BOX, currents_file, in_process_server, upload
from tests.unit.test_cmems_fetch import FakeToolbox

GLORYS = Path(__file__).resolve().parents[3] / "shared" / "data" / "cmems_mod_glo_phy_my_0.083_P1D-m_1651537454695.nc"


@pytest.mark.skipif(not GLORYS.is_file(), reason="needs ../shared/data's GLORYS file")
def test_uploaded_window_and_timed_plan(client: httpx.Client) -> None:
    form = {"source": "netcdf", "bbox": "-46,-28,-44,-26", "time_start": "2016-09-14T00:00:00Z", "time_end": "2016-09-17T00:00:00Z"}
    response = client.post("/v1/fields", files={"file": ("glorys.nc", GLORYS.read_bytes(), "application/x-netcdf")}, data=form)
    assert response.status_code in (200, 201), response.text
    field = response.json()
    assert field["times"] == ["2016-09-14T12:00:00Z", "2016-09-15T12:00:00Z", "2016-09-16T12:00:00Z"]
    body = {"goal_lonlat": [-44.3, -26.3], "starts_lonlat": [[-45.7, -27.7]], "vessel": {"speed": 1.0}, "max_steps": 400}
    paths = {}
    for strategy in ("timed", "static"):
        r = client.post(f"/v1/fields/{field['id']}/plan", json={**body, "departure": "2016-09-14T12:00:00Z", "strategy": strategy})
        assert r.status_code == 200, r.text
        assert r.json()["strategy"] == strategy  # the answer says which planner made it
        paths[strategy] = r.json()["paths"][0]
    timed = paths["timed"]
    assert timed["reached"] and timed["departure"] == "2016-09-14T12:00:00Z" and timed["effort_ratio"] == 1
    assert timed["arrival"] > timed["departure"] and timed["beyond_data_s"] >= 0
    assert paths["static"]["effort"] >= timed["effort"] * 0.999
    bad = client.post(f"/v1/fields/{field['id']}/plan", json={**body, "departure": 12})
    assert bad.status_code == 422 and "departure" in bad.text


DRIFTING = {
    "source": "lamb",
    "name": "drifting-north",
    "bounds": {"x_min": 0, "x_max": 60, "y_min": 0, "y_max": 40},
    "vortices": [{"x": 30, "y": 0, "delta": 8, "gamma": 150, "drift": [0.0, 0.5]}],
}
"""One strong vortex drifting north at 0.5 m/s across the line from (5, 20) to the goal (55, 20)."""
PROBLEM = {"goal": [55, 20], "vessel": {"speed": 1.0, "step_length": 3.0}, "max_steps": 60}
START = [[5.0, 20.0]]


def test_a_drifting_lamb_field_over_http(client: httpx.Client) -> None:
    created = client.post("/v1/fields", json=DRIFTING)
    assert created.status_code in (200, 201), created.text
    field = created.json()
    # An analytic field holds at every time: its one reference time is t = 0, where the centres are as given.
    assert field["times"] == [0.0] and field["geo"] is None
    again = client.post("/v1/fields", json=DRIFTING)
    assert again.status_code == 200 and again.json()["id"] == field["id"]
    still = {**DRIFTING, "vortices": [{**DRIFTING["vortices"][0], "drift": [0, 0]}]}
    plain = {**DRIFTING, "vortices": [{k: v for k, v in DRIFTING["vortices"][0].items() if k != "drift"}]}
    assert client.post("/v1/fields", json=still).json()["id"] == client.post("/v1/fields", json=plain).json()["id"] != field["id"]
    for drift, reason in (([200, 0], "over the limit"), ([1], "required"), ([1, "fast"], "number"), ([1, 2, 3], "at most 2")):
        bad = client.post("/v1/fields", json={**DRIFTING, "vortices": [{**DRIFTING["vortices"][0], "drift": drift}]})
        assert bad.status_code == 422, bad.text
        assert bad.json()["detail"][0]["loc"][:4] == ["body", "vortices", 0, "drift"] and reason in bad.text, bad.text
    # The timed planner sees the vortex move: the same start costs differently at two departures.
    efforts = []
    for departure in (0, 40):
        r = client.post(f"/v1/fields/{field['id']}/plan", json={**PROBLEM, "starts": START, "departure": departure})
        assert r.status_code == 200, r.text
        (path,) = r.json()["paths"]
        assert path["reached"] and path["departure"] == departure and path["beyond_data_s"] == 0
        efforts.append(path["effort"])
    assert abs(efforts[0] - efforts[1]) > 0.01 * efforts[0]


def test_the_field_says_whether_its_flow_changes_in_time(client: httpx.Client, tmp_path: Path) -> None:
    """``time_varying``: drifting vortices list one time (t = 0) yet move; a window of snapshots changes; still
    vortices and a single snapshot hold at every time. The read and the list say what the create said."""

    def lamb(scenario: str) -> httpx.Response:
        spec = json.loads((SCENARIOS / scenario).read_text())
        return client.post("/v1/fields", json={"source": "lamb", "bounds": spec["bounds"], "vortices": spec["vortices"]})

    data = currents_file(tmp_path / "three-hours.nc").read_bytes()
    window = {"time": "", "time_start": "2024-03-01T10:00:00Z", "time_end": "2024-03-01T12:00:00Z"}
    created = {
        "static lamb": (lamb("paper-exp1.json"), False),
        "drifting vortices": (lamb("drifting-vortices.json"), True),
        "gridded window": (upload(client, data, **window), True),
        "gridded snapshot": (upload(client, data), False),
    }
    listed: dict[str, Any] = {}
    while page := client.get("/v1/fields", params={"limit": 500, "offset": len(listed)}).json()["items"]:  # and other tests' fields
        listed.update((f["id"], f) for f in page)
    for name, (response, changes) in created.items():
        assert response.status_code in (200, 201), (name, response.text)
        field = response.json()
        assert field["time_varying"] is changes, (name, field)
        assert len(field["times"]) == (3 if name == "gridded window" else 1), (name, field["times"])
        assert client.get(f"/v1/fields/{field['id']}").json()["time_varying"] is changes, name
        assert listed[field["id"]]["time_varying"] is changes, name


def test_dqn_job_on_a_drifting_field_routes_at_departures_against_a_chosen_reference(client: httpx.Client) -> None:
    field_id = client.post("/v1/fields", json=DRIFTING).json()["id"]
    body = {
        **PROBLEM,
        "field_id": field_id,
        "algorithm": "dqn",
        "episodes": 300,
        "seed": 0,
        "departure_window": [0, 60],
        "hyperparameters": {"learning_starts": 256, "num_envs": 16, "tau": 0.01, "threads": 1},
    }
    submitted = client.post("/v1/jobs", json=body)
    assert submitted.status_code == 202, submitted.text
    job = wait_for_job(client, submitted.json()["id"], {"succeeded"}, timeout=300)
    policy = policy_from_bytes(client.get(f"/v1/jobs/{job['id']}/policy").content)
    assert isinstance(policy, NetworkPolicy) and policy.layers[0][0].shape == (64, 3)
    assert policy.meta["time_input"] == {"origin": 0.0, "span": 240.0} and policy.meta["departure_window"] == [0.0, 60.0]

    routes: dict[tuple[int, str], dict[str, Any]] = {}
    for departure in (0, 60):
        for strategy in ("timed", "static"):
            r = client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": START, "departure": departure, "strategy": strategy})
            assert r.status_code == 200, r.text
            assert r.json()["strategy"] == strategy
            (routes[departure, strategy],) = r.json()["paths"]
            assert routes[departure, strategy]["departure"] == departure
    assert client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": START}).json()["strategy"] == "timed"  # the default
    early, late = routes[0, "timed"], routes[60, "timed"]
    assert early["points"] != late["points"], "the policy routes the same at both departures: it ignores time"
    for departure in (0, 60):
        route = routes[departure, "timed"]
        assert routes[departure, "static"]["points"] == route["points"]  # the policy's route; only its reference changes
        if route["reached"]:
            for strategy in ("timed", "static"):
                plan = client.post(
                    f"/v1/fields/{field_id}/plan", json={**PROBLEM, "starts": START, "departure": departure, "strategy": strategy}
                )
                reference = plan.json()["paths"][0]["effort"]
                assert routes[departure, strategy]["effort_ratio"] == pytest.approx(route["effort"] / reference, rel=1e-4)
    bad = client.post(f"/v1/jobs/{job['id']}/paths", json={"starts": START, "strategy": "fastest"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["body", "strategy"], bad.text


def test_a_tabular_job_with_time_bins_gets_episodes_for_every_bin(client: httpx.Client) -> None:
    """No episodes in the request: 20,000 per bin (8 bins at 20,000 missed the goal at 5 of 12 seed-starts on the drifting vortices)."""
    field_id = client.post("/v1/fields", json=DRIFTING).json()["id"]
    for hyperparameters, episodes in (({"time_bins": 8}, 160_000), ({}, 20_000)):
        submitted = client.post(
            "/v1/jobs", json={**PROBLEM, "field_id": field_id, "algorithm": "qlearning", "hyperparameters": hyperparameters}
        )
        assert submitted.status_code == 202, submitted.text
        assert submitted.json()["episodes"] == episodes
        client.delete(f"/v1/jobs/{submitted.json()['id']}")


@pytest.fixture
def cmems_store(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> FakeToolbox:
    """The fake toolbox over a store of 2024-03-01 10, 11 and 12 h; no credentials from this machine."""
    import copernicusmarine

    for name in ("COPERNICUSMARINE_SERVICE_USERNAME", "COPERNICUSMARINE_SERVICE_PASSWORD"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))
    fake = FakeToolbox(currents_file(tmp_path / "store.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0)))
    monkeypatch.setattr(copernicusmarine, "open_dataset", fake)
    return fake


@pytest.fixture
def cmems(database: Any, tmp_path: Path, cmems_store: FakeToolbox) -> Iterator[httpx.Client]:
    settings = {"database_url": database.url, "cache_dir": tmp_path / "cache", "cmems_username": "alice", "cmems_password": "secret"}
    with in_process_server(**settings) as url, httpx.Client(base_url=url, timeout=60) as client:
        yield client


def test_a_cmems_window_keeps_every_snapshot(cmems: httpx.Client, cmems_store: FakeToolbox) -> None:
    body = {"source": "cmems", "bbox": BOX, "time_start": "2024-03-01T10:20:00Z", "time_end": "2024-03-01T11:40:00Z"}
    created = cmems.post("/v1/fields", json=body)
    assert created.status_code == 201, created.text
    field = created.json()
    assert field["times"] == ["2024-03-01T10:00:00Z", "2024-03-01T11:00:00Z", "2024-03-01T12:00:00Z"]
    assert field["time"] == "2024-03-01T10:00:00Z"
    (call,) = cmems_store.calls
    assert (call["start_datetime"].hour, call["end_datetime"].hour) == (10, 12)
    again = cmems.post("/v1/fields", json={**body, "time_start": "2024-03-01T10:05:00Z"})  # snaps to the same steps
    assert again.status_code == 200 and again.json()["id"] == field["id"] and len(cmems_store.calls) == 1
    snapshot = cmems.post("/v1/fields", json={"source": "cmems", "bbox": BOX, "time": "2024-03-01T10:00:00Z"}).json()
    assert snapshot["id"] != field["id"] and snapshot["times"] == ["2024-03-01T10:00:00Z"]
    plan = {"goal_lonlat": [-44.7, -27.1], "starts_lonlat": [[-45.4, -27.4]], "departure": "2024-03-01T10:30:00Z"}
    routed = cmems.post(f"/v1/fields/{field['id']}/plan", json=plan)
    assert routed.status_code == 200, routed.text
    assert routed.json()["paths"][0]["departure"] == "2024-03-01T10:30:00Z"
    cases = [
        ({**body, "time": "2024-03-01T10:00:00Z"}, "time_start"),  # a snapshot and a window at once
        ({**body, "time_end": "2024-03-01T09:00:00Z"}, "time_end"),  # before the start
        ({**body, "time_end": "2024-03-01T18:00:00Z"}, "time_end"),  # past the data's last step (12 h)
        ({**body, "time_start": "soon"}, "time_start"),
        ({"source": "cmems", "bbox": BOX, "time_end": "2024-03-01T11:00:00Z"}, "time_start"),
    ]
    for bad, name in cases:
        response = cmems.post("/v1/fields", json=bad)
        assert response.status_code == 422, (bad, response.text)
        assert response.json()["detail"][0]["loc"] == ["body", name], response.json()
    assert np.all([c["start_datetime"] <= c["end_datetime"] for c in cmems_store.calls])
