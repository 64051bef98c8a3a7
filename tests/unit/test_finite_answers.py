"""The route documents' last line against a bare Infinity or NaN (issue 11): a 422 naming the number."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fastapi.exceptions import RequestValidationError

from app.api.export import non_finite, route_document
from app.domain.export import RouteFormat
from app.domain.navigation.paths import PathResult
from app.domain.navigation.world import Legs
from app.domain.routes import Route


def route(effort: float = 1.5, point: float = 2.0) -> dict[str, object]:
    return {
        "start": [0.0, 0.0], "reached": True, "steps": 1, "effort": effort, "time": 1.0, "distance": 2.0,
        "points": [[0.0, 0.0], [point, 0.0]], "effort_ratio": 1.0, "step_effort": [effort], "reason": None,
    }  # fmt: skip


def route_value(effort: float = 1.5) -> Route:
    """A route value whose effort overflowed (as ``build_route`` would hold it)."""
    legs = Legs(np.array([effort]), np.array([0.0, 1.0]), np.array([0.0]))
    path = PathResult((0.0, 0.0), True, 1, effort, 1.0, 2.0, np.array([[0.0, 0.0], [2.0, 0.0]]), 1.0, legs=legs)
    return Route(path, 0.0, None, None, None)


def test_non_finite_names_the_first_bad_number() -> None:
    assert non_finite([route(), route()], "paths") is None
    assert non_finite([route(), route(effort=math.inf)], "paths") == "paths[1].effort"
    assert non_finite([route(point=math.nan)], "paths") == "paths[0].points[1][0]"


@pytest.mark.parametrize("fmt", [RouteFormat.JSON, RouteFormat.GEOJSON])
def test_route_documents_refuse_non_finite_numbers(fmt: RouteFormat) -> None:
    assert b"Infinity" not in route_document([route_value()], fmt, "planner").body
    with pytest.raises(RequestValidationError) as refused:
        route_document([route_value(effort=math.inf)], fmt, "planner")
    assert "paths[0].effort is not a finite number" in refused.value.errors()[0]["msg"]
