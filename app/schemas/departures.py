"""``POST /v1/fields/{id}/departures``: the best departure in a window (issue 17 section 2)."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, Field

from app.schemas.common import FiniteFloat
from app.schemas.fields import RouteProblem
from app.schemas.paths import UNITS

TIME_DOC = "ISO-8601 on a geographic field, seconds on a metric one"


class DeparturesRequest(RouteProblem):
    """The navigation problem of ``/plan`` (goal, obstacles, vessel, starts) and the departures to try."""

    window: tuple[str | FiniteFloat, str | FiniteFloat] = Field(
        description=f"[start, end]: the first and the last departure ({TIME_DOC}); inside the field's data span."
    )
    every: str | FiniteFloat = Field(description="Step between departures: an ISO-8601 duration (PT6H, P1D) or seconds.")
    arrive_by: str | FiniteFloat | None = Field(
        default=None, description=f"Deadline ({TIME_DOC}): each route is the least-effort one that arrives by it."
    )


class DeparturesOut(BaseModel):
    """Every (start, departure) route, and per start (aligned with the starts; null where none arrives) the
    least-effort departure that arrives and the latest one that meets ``arrive_by`` (empty without it)."""

    units: dict[str, str] = Field(default_factory=lambda: dict(UNITS))
    departures: list[dict[str, Any]] = Field(
        description="One per (start, departure), start by start: departure, start, start_lonlat, reached, effort, time, "
        "arrival, beyond_data_s, max_through_water_speed, points, lonlat."
    )
    best: list[dict[str, Any] | None]
    latest: list[dict[str, Any] | None]
    provenance: dict[str, Any] | None = Field(default=None, description="What the answer stands on, as /plan's (field, source, data span, request hash, version).")
