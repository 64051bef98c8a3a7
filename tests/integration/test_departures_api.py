"""``POST /v1/fields/{id}/departures`` on the real service (its departures run as Ray tasks), issue 17 section 2.

The answer is checked against an independent re-integration of each route (the Lamb formula written
out in tests/unit/test_cli_departures.py) and against ``/plan`` at the same departure and deadline.
"""

from __future__ import annotations

import httpx
import pytest

from tests.integration.conftest import server_log_tail, wait_for_job
from tests.integration.test_timevarying_api import DRIFTING, PROBLEM
from tests.unit.test_cli_departures import SCENARIO, effort_and_need

STARTS = [[5.0, 20.0], [5.0, 30.0]]
ARRIVE_BY = 62.0


def test_the_best_departure_in_a_window_over_http(client: httpx.Client, service: str) -> None:
    assert DRIFTING["vortices"] == SCENARIO["vortices"] and PROBLEM["goal"] == SCENARIO["goal"]  # the re-integration's field
    field_id = client.post("/v1/fields", json=DRIFTING).json()["id"]
    # The service runs Ray once a job has started it (the embedded worker starts it for its first job).
    job = client.post("/v1/jobs", json={**PROBLEM, "field_id": field_id, "algorithm": "qlearning", "episodes": 10})
    assert job.status_code == 202, job.text
    wait_for_job(client, job.json()["id"], {"succeeded"}, timeout=120)
    body = {**PROBLEM, "starts": STARTS, "window": [0, 40], "every": "PT10S", "arrive_by": ARRIVE_BY}
    r = client.post(f"/v1/fields/{field_id}/departures", json=body, timeout=300)  # Ray's workers may compile the planner first
    assert r.status_code == 200, r.text
    answer = r.json()
    assert "departures: 5 departures x 2 starts on ray" in server_log_tail(service)  # the service's Ray ran them
    entries = answer["departures"]
    assert [(e["start"], e["departure"]) for e in entries] == [(s, float(d)) for s in STARTS for d in range(0, 41, 10)]
    for e in entries:
        assert e["arrival"] == pytest.approx(e["departure"] + e["time"], abs=1e-5)
        if e["reached"]:
            effort, need = effort_and_need(e["points"], e["departure"])
            assert e["arrival"] <= ARRIVE_BY + 1e-6
            assert e["effort"] == pytest.approx(effort, rel=5e-3) and e["max_through_water_speed"] == pytest.approx(need, rel=2e-2)
    for i, start in enumerate(STARTS):
        mine = [e for e in entries if e["start"] == start and e["reached"]]
        assert answer["best"][i] == min(mine, key=lambda e: e["effort"])
        assert answer["latest"][i] == max(mine, key=lambda e: e["departure"])
    plan = client.post(f"/v1/fields/{field_id}/plan", json={**PROBLEM, "starts": STARTS[:1], "departure": 10, "arrive_by": ARRIVE_BY})
    assert plan.status_code == 200, plan.text
    (route,) = plan.json()["paths"]
    assert route["effort"] == pytest.approx(entries[1]["effort"], rel=1e-9) and route["points"] == entries[1]["points"]
    for bad, field in (({"every": "PT0.01S"}, "every"), ({"window": [0, 1e17]}, "window"), ({"every": "soon"}, "every")):
        r = client.post(f"/v1/fields/{field_id}/departures", json={**body, **bad})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"][-1] == field, r.text
