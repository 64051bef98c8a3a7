"""``flowroute plan --strategy all``: the routes of static, replan and timed in one answer (issue 17 section 4)."""

from __future__ import annotations

import json

import pytest

from tests.unit.test_cli_departures import effort_and_need, flowroute, scenario  # noqa: F401 (the module fixture)


def test_plan_all_answers_the_three_strategies(scenario: str) -> None:  # noqa: F811
    run = flowroute("plan", scenario, "--start-xy", "5,30", "--strategy", "all", "--departure", "10", "--json")
    assert run.returncode == 0, run.stderr
    routes = json.loads(run.stdout)["paths"]
    assert [r["strategy"] for r in routes] == ["static", "replan", "timed"]
    timed = routes[2]
    for r in routes:
        assert r["reached"] and r["departure"] == 10
        assert r["effort"] == pytest.approx(effort_and_need(r["points"], 10.0)[0], rel=5e-3)
        assert r["effort_ratio"] == pytest.approx(r["effort"] / timed["effort"], rel=1e-5)
    assert routes[0]["effort"] > timed["effort"] * 1.001, "the static route should pay for ignoring the vortex's drift"
    bad = flowroute("plan", scenario, "--strategy", "all", "--arrive-by", "60", "--json")
    assert bad.returncode == 2 and "arrive_by" in bad.stderr, bad.stderr
