"""Answers say what data they stand on (issue 17 section 4, issue 18 "Clocks"), over HTTP on the real service.

On a gridded field with several times a departure outside the data (or a training window) is a
422 naming ``departure`` (``departure_window``) and the data's span in ISO; on a Lamb field
departures beyond +-100 years are refused. Route answers on gridded fields carry the span.
"""

from __future__ import annotations

from pathlib import Path

import httpx

from tests.integration.real_fields import currents_file, upload
from tests.integration.test_timevarying_api import DRIFTING, PROBLEM, START

TIMES = ("2024-03-01T10:00", "2024-03-01T11:00", "2024-03-01T12:00")
FIRST, LAST = "2024-03-01T10:00:00Z", "2024-03-01T12:00:00Z"
GOAL_LONLAT = [-44.7, -27.15]
STARTS_LONLAT = [[-45.3, -27.15]]


def _windowed_field(client: httpx.Client, tmp_path: Path) -> str:
    data = currents_file(tmp_path / "three-hours.nc", times=TIMES).read_bytes()
    r = upload(client, data, time="", time_start=FIRST, time_end=LAST)
    assert r.status_code in (200, 201), r.text
    assert r.json()["times"] == [FIRST, "2024-03-01T11:00:00Z", LAST]
    return str(r.json()["id"])


def _refusal(r: httpx.Response, field: str) -> str:
    assert r.status_code == 422, r.text
    (error,) = r.json()["detail"]
    assert error["loc"][-1] == field, error
    return str(error["msg"])


def test_a_departure_outside_the_data_is_refused_naming_the_span(client: httpx.Client, tmp_path: Path) -> None:
    field_id = _windowed_field(client, tmp_path)
    body = {"goal_lonlat": GOAL_LONLAT, "starts_lonlat": STARTS_LONLAT, "vessel": {"speed": 2.0}}
    for departure, where in (("2024-03-01T13:00:00Z", "after"), ("2023-01-01T00:00:00Z", "before")):
        msg = _refusal(client.post(f"/v1/fields/{field_id}/plan", json={**body, "departure": departure}), "departure")
        assert where in msg and FIRST in msg and LAST in msg, msg
    ok = client.post(f"/v1/fields/{field_id}/plan", json={**body, "departure": "2024-03-01T11:00:00Z"})
    assert ok.status_code == 200, ok.text
    (path,) = ok.json()["paths"]
    assert path["data_start"] == FIRST and path["data_end"] == LAST and path["departure"] == "2024-03-01T11:00:00Z"
    problem = {"goal_lonlat": GOAL_LONLAT, "vessel": {"speed": 2.0}}
    job = {**problem, "field_id": field_id, "algorithm": "qlearning", "episodes": 10, "departure_window": [FIRST, "2024-03-02T00:00:00Z"]}
    msg = _refusal(client.post("/v1/jobs", json=job), "departure_window")
    assert FIRST in msg and LAST in msg, msg


def test_absurd_clocks_on_an_analytic_field_are_refused(client: httpx.Client) -> None:
    field_id = client.post("/v1/fields", json=DRIFTING).json()["id"]
    for departure in (1e17, -4e9):
        msg = _refusal(client.post(f"/v1/fields/{field_id}/plan", json={**PROBLEM, "starts": START, "departure": departure}), "departure")
        assert "100 years" in msg, msg
    ok = client.post(f"/v1/fields/{field_id}/plan", json={**PROBLEM, "starts": START, "departure": 3e9})  # 95 years: still a clock
    assert ok.status_code == 200, ok.text
    (path,) = ok.json()["paths"]
    assert path["reached"] and path["time"] > 0 and "data_start" not in path  # no data span on an analytic field
    job = {**PROBLEM, "field_id": field_id, "algorithm": "qlearning", "episodes": 10, "departure_window": [0, 1e17]}
    assert "100 years" in _refusal(client.post("/v1/jobs", json=job), "departure_window")
