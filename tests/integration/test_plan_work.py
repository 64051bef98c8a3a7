"""Issue 18: planner work on a field that changes in time is estimated before it starts, and work
whose client is gone stops.

On the long-lived ``service`` of conftest (a real `flowroute serve`, SQLite and PostgreSQL). Each
refusal test failed on the code before the fix: the same request ran for minutes there, so every
wait here is bounded (a client timeout of a few seconds) and an old server fails fast.
"""

from __future__ import annotations

import math
import threading
import time
from typing import Any

import httpx
import pytest

from tests.integration.conftest import server_log_tail

BOUNDS = {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100}


def drifting_field(client: httpx.Client, tag: float) -> str:
    """A field of its own: the conftest Exp 1 box with one vortex drifting north (time-varying)."""
    body = {
        "source": "lamb",
        "name": f"drift-{tag}",
        "bounds": BOUNDS,
        "vortices": [
            {"x": 30, "y": 30, "delta": 10, "gamma": -50},
            {"x": 70, "y": 20, "delta": 10, "gamma": 50 + tag, "drift": [0.0, 0.5]},
        ],
    }
    response = client.post("/v1/fields", json=body)
    assert response.status_code in (200, 201), response.text
    return str(response.json()["id"])


def refused(client: httpx.Client, url: str, body: dict[str, Any]) -> tuple[list[Any], str, float]:
    """POST twice, expecting prompt 422s: the second's ``loc``, message and seconds (the first query of a
    field builds its world, and a fresh server's kernels load; an old server's minutes-long search ends
    the test at the client's timeout instead)."""
    for _ in range(2):
        started = time.monotonic()
        try:
            response = client.post(url, json=body, timeout=8)
        except httpx.ReadTimeout:
            pytest.fail(
                f"no answer within 8 s: the work was not estimated before it started ({len(body['starts'])} starts, {body['vessel']})"
            )
        elapsed = time.monotonic() - started
        assert response.status_code == 422, response.text
    detail = response.json()["detail"][0]
    return list(detail["loc"]), str(detail["msg"]), elapsed


@pytest.mark.parametrize("strategy", ["timed", "static", "replan"])
def test_a_fine_step_on_a_drifting_field_is_refused_at_once(client: httpx.Client, strategy: str) -> None:
    """A step refused on a static field (the lattice search would take minutes) used to run for
    minutes and take 1.3-2.6 GB on a drifting one, whatever the strategy."""
    field = drifting_field(client, 0.1 + time.time() % 1)
    body = {"goal": [100, 50], "starts": [[10, 20]], "vessel": {"step_length": 0.05}, "strategy": strategy}
    loc, msg, seconds = refused(client, f"/v1/fields/{field}/plan", body)
    assert loc == ["body", "vessel", "step_length"] and "use a longer step" in msg, msg
    assert seconds < 1.0, f"refused after {seconds:.2f} s"


def test_many_starts_of_a_timed_plan_are_refused_naming_starts(client: httpx.Client) -> None:
    """Each start is one time-dependent search: 1,000 of them were searched one by one for minutes."""
    field = drifting_field(client, 0.2 + time.time() % 1)
    starts = [[5 + (i % 40) * 0.5, 5 + (i // 40) * 0.5] for i in range(1000)]
    body = {"goal": [100, 50], "starts": starts, "vessel": {"step_length": 3.0}}
    loc, msg, seconds = refused(client, f"/v1/fields/{field}/plan", body)
    assert loc == ["body", "starts"] and "FLOWROUTE_MAX_PLAN_WORK" in msg, msg
    allowed = int(msg.split("at most ")[1].split(" ")[0])  # the message says how many would pass
    assert 1 <= allowed < 1000 and seconds < 1.0


def test_replan_with_a_slow_vessel_is_refused_naming_the_speed(client: httpx.Client) -> None:
    """``replan`` plans again every day of the voyage: at 1 mm/s a 100 m voyage is over a day, and
    each re-plan was a new lattice search kept in memory (about 1 MB/s of growth)."""
    field = drifting_field(client, 0.3 + time.time() % 1)
    body = {"goal": [100, 50], "starts": [[10, 20]], "vessel": {"speed": 0.001, "step_length": 1.5}, "strategy": "replan"}
    loc, msg, seconds = refused(client, f"/v1/fields/{field}/plan", body)
    assert loc == ["body", "vessel", "speed"] and "re-plan" in msg and "FLOWROUTE_MAX_PLAN_WORK" in msg, msg
    # The estimate counts a re-plan per day of a route at most the box's perimeter long (independent count here).
    perimeter = 2 * (120 + 100)
    assert f"{math.ceil(perimeter / (0.001 * 86_400))} re-plans" in msg, msg
    assert seconds < 1.0


def test_a_plan_whose_client_is_gone_stops(client: httpx.Client, service: str) -> None:
    """A client that hangs up no longer holds a thread for the rest of a long search."""
    field = drifting_field(client, 0.4 + time.time() % 1)
    starts = [[10.0, 20.0], [12.0, 80.0]]  # under the limit, but seconds of time-dependent search each
    body = {"goal": [100, 50], "starts": starts, "vessel": {"step_length": 2.0}}
    gone = threading.Event()

    def hang_up() -> None:
        try:
            httpx.post(f"{service}/v1/fields/{field}/plan", json=body, timeout=1.0)
        except httpx.ReadTimeout:
            gone.set()

    thread = threading.Thread(target=hang_up)
    thread.start()
    thread.join(10)
    assert gone.is_set(), "the plan answered within a second: make it heavier"
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and f"field {field}: the client is gone" not in server_log_tail(service, 20_000):
        time.sleep(0.2)
    assert f"field {field}: the client is gone" in server_log_tail(service, 20_000), server_log_tail(service)
