"""The viewer's only way to the data: the FlowRoute HTTP API (``/v1``), over httpx.

The viewer never opens the database, so it can run on another machine than the service and
sees exactly what any API user sees. Errors come back as ``ApiError`` carrying the status and
the API's message (e.g. a 422 "starts[0]: inside an obstacle"), which the GUI shows as text.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import httpx

from frontend.mapframe import FieldGrid

JSON = dict[str, Any]


class ApiError(Exception):
    """The API answered with a non-2xx status (or could not be reached: status 0)."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(f"HTTP {status}: {message}" if status else message)
        self.status = status
        self.message = message


def _error_message(response: httpx.Response) -> str:
    """The human part of an error body: FastAPI's ``detail`` (a string or a list of issues) or the raw text."""
    try:
        body = response.json()
    except ValueError:
        return response.text or response.reason_phrase
    detail = body.get("detail", body) if isinstance(body, dict) else body
    if isinstance(detail, list):
        parts = []
        for item in detail:
            if isinstance(item, dict):
                loc = ".".join(str(p) for p in item.get("loc", ()) if p != "body")
                parts.append(f"{loc}: {item.get('msg', item)}" if loc else str(item.get("msg", item)))
            else:
                parts.append(str(item))
        return "; ".join(parts)
    if isinstance(detail, dict):
        field, reason = detail.get("field"), detail.get("reason") or detail.get("message")
        return f"{field}: {reason}" if field and reason else str(reason or detail)
    return str(detail)


SWEEP_TIMEOUT_S = 600.0
"""A departure sweep plans every departure: it may take minutes on a large field."""


class FlowRouteClient:
    """Typed calls for the endpoints the viewer uses; one pooled connection per process."""

    def __init__(
        self, base_url: str, *, timeout: float = 60.0, transport: httpx.BaseTransport | None = None, api_key: str | None = None
    ) -> None:
        headers = {"X-API-Key": api_key} if api_key else {}  # the viewer's own key (FLOWROUTE_VIEWER_API_KEY)
        self._http = httpx.Client(base_url=base_url.rstrip("/"), timeout=timeout, transport=transport, headers=headers)

    def close(self) -> None:
        self._http.close()

    def _request(self, method: str, path: str, **kwargs: Any) -> Any:
        try:
            response = self._http.request(method, path, **kwargs)
        except httpx.HTTPError as exc:
            raise ApiError(0, f"API unreachable at {self._http.base_url}: {exc}") from exc
        if response.status_code >= 400:
            raise ApiError(response.status_code, _error_message(response))
        return response.json()

    def fields(self) -> list[JSON]:
        items: list[JSON] = self._request("GET", "/v1/fields")["items"]
        return items

    def field(self, field_id: str) -> JSON:
        body: JSON = self._request("GET", f"/v1/fields/{field_id}")
        return body

    def grid(self, field_id: str, nx: int, ny: int, time: str | float | None = None) -> FieldGrid:
        """The flow on an ``ny x nx`` lattice at ``time`` (ISO-8601 or s; default: the field's first time)."""
        params: dict[str, str | int | float] = {"nx": nx, "ny": ny}
        if time is not None:
            params["time"] = time
        return FieldGrid.from_json(self._request("GET", f"/v1/fields/{field_id}/grid", params=params))

    def jobs(self, *, field_id: str | None = None, status: str | None = None, batch_id: str | None = None) -> list[JSON]:
        params = {k: v for k, v in {"field_id": field_id, "status": status, "batch_id": batch_id}.items() if v is not None}
        items: list[JSON] = self._request("GET", "/v1/jobs", params=params)["items"]
        return items

    def curve(self, job_id: str) -> JSON:
        body: JSON = self._request("GET", f"/v1/jobs/{job_id}/curve")
        return body

    def batch(self, batch_id: str) -> JSON:
        body: JSON = self._request("GET", f"/v1/batches/{batch_id}")
        return body

    def paths(self, job_id: str, starts: Sequence[Sequence[float]], departure: str | float | None = None) -> list[JSON]:
        """The trained policy's routes from ``starts`` (m) leaving at ``departure`` (default: the field's first
        time); each carries effort, time, departure, arrival, distance, points."""
        payload: JSON = {"starts": [list(map(float, s)) for s in starts]}
        if departure is not None:
            payload["departure"] = departure
        body = self._request("POST", f"/v1/jobs/{job_id}/paths", json=payload)
        paths: list[JSON] = body["paths"]
        return paths

    def departures(self, field_id: str, body: Mapping[str, Any]) -> JSON:
        """``POST /v1/fields/{id}/departures``: every departure's route, ``best`` and ``latest`` per start."""
        answer: JSON = self._request("POST", f"/v1/fields/{field_id}/departures", json=dict(body), timeout=SWEEP_TIMEOUT_S)
        return answer

    def plan(
        self,
        field_id: str,
        goal: Sequence[float],
        obstacles: Sequence[Any],
        starts: Sequence[Sequence[float]],
        vessel: Mapping[str, Any] | None = None,
        departure: str | float | None = None,
    ) -> list[JSON]:
        """The full-knowledge planner's reference routes for the same goal, obstacles, vessel and departure as a job's."""
        payload: JSON = {"goal": list(goal), "obstacles": list(obstacles), "starts": [list(map(float, s)) for s in starts]}
        if vessel:
            payload["vessel"] = dict(vessel)
        if departure is not None:
            payload["departure"] = departure
        paths: list[JSON] = self._request("POST", f"/v1/fields/{field_id}/plan", json=payload)["paths"]
        return paths
