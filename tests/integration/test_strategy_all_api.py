"""``/plan`` with ``"strategy": "all"`` on the real service: static, replan and timed in one answer (issue 17 section 4)."""

from __future__ import annotations

import httpx
import pytest

from tests.integration.test_timevarying_api import DRIFTING, PROBLEM
from tests.unit.test_cli_departures import effort_and_need

STARTS = [[5.0, 20.0], [5.0, 30.0]]


def test_plan_all_answers_each_strategy_once(client: httpx.Client) -> None:
    field_id = client.post("/v1/fields", json=DRIFTING).json()["id"]
    body = {**PROBLEM, "starts": STARTS, "departure": 10}
    alone = client.post(f"/v1/fields/{field_id}/plan", json={**body, "strategy": "static"}, timeout=300)  # compiles the planners first
    assert alone.status_code == 200, alone.text
    r = client.post(f"/v1/fields/{field_id}/plan", json={**body, "strategy": "all"}, timeout=300)
    assert r.status_code == 200, r.text
    answer = r.json()
    assert answer["strategy"] == "all"
    paths = answer["paths"]
    assert [(p["strategy"], p["start"]) for p in paths] == [(s, start) for s in ("static", "replan", "timed") for start in STARTS]
    timed = {tuple(p["start"]): p for p in paths if p["strategy"] == "timed"}
    for p in paths:
        assert p["reached"] and p["effort"] == pytest.approx(effort_and_need(p["points"], 10.0)[0], rel=5e-3)
        assert p["effort_ratio"] == pytest.approx(p["effort"] / timed[tuple(p["start"])]["effort"], rel=1e-5)
    assert [p["points"] for p in alone.json()["paths"]] == [p["points"] for p in paths[:2]]
    bad = client.post(f"/v1/fields/{field_id}/plan", json={**body, "strategy": "all", "arrive_by": 60})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"][-1] == "arrive_by", bad.text
