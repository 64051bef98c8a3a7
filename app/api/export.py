"""Route documents on the API: ``?format=json|geojson|gpx|rtz`` or the ``Accept`` header picks the
format; GeoJSON, GPX and RTZ are rendered by the domain's ``render_routes`` (the CLI's exporter).

``?format=`` wins over ``Accept``; without either (or with ``*/*``) the answer is the usual
JSON ``{"paths": [...]}``. GPX or RTZ on a metric field, and RTZ of several routes, are a 422 naming ``format``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import Query, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import BaseModel

from app.domain.errors import InvalidInput
from app.domain.export import MEDIA_TYPES, RouteFormat, render_routes
from app.domain.routes import Route

FormatQuery = Annotated[
    Literal["json", "geojson", "gpx", "rtz"] | None,
    Query(
        alias="format",
        description="json (default), geojson (application/geo+json), gpx (application/gpx+xml) or rtz (RTZ 1.2, one route); gpx and rtz on geographic fields",
    ),
]

ROUTE_DOCUMENTS: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "the routes: JSON by default, GeoJSON, GPX 1.1 or RTZ 1.2 by ?format= or Accept",
        "content": {MEDIA_TYPES[RouteFormat.GEOJSON]: {}, MEDIA_TYPES[RouteFormat.GPX]: {}, MEDIA_TYPES[RouteFormat.RTZ]: {}},
    }
}
"""OpenAPI for the two route endpoints: the extra media types they answer with."""

_BY_MEDIA_TYPE = {media: fmt for fmt, media in MEDIA_TYPES.items()}


def _accepted(accept: str) -> RouteFormat:
    """The route format the ``Accept`` header prefers (highest q, then order); JSON when none is named."""
    best: tuple[float, int, RouteFormat] | None = None
    for order, item in enumerate(accept.split(",")):
        media, *params = (part.strip().lower() for part in item.split(";"))
        fmt = _BY_MEDIA_TYPE.get(media)
        if fmt is None:
            continue
        q = 1.0
        for param in params:
            if param.startswith("q="):
                try:
                    q = float(param[2:])
                except ValueError:
                    q = 0.0
        if q > 0 and (best is None or (q, -order) > (best[0], -best[1])):
            best = (q, order, fmt)
    return RouteFormat.JSON if best is None else best[2]


def negotiate(request: Request, format_: str | None) -> RouteFormat:
    """``?format=`` if given, else the ``Accept`` header."""
    return RouteFormat(format_) if format_ is not None else _accepted(request.headers.get("accept", ""))


def non_finite(value: Any, where: str) -> str | None:
    """The first number in ``value`` that is infinite or NaN, as ``paths[0].effort``; None when all are finite."""
    if isinstance(value, float):
        return None if math.isfinite(value) else where
    if isinstance(value, dict):
        return next((w for k, v in value.items() if (w := non_finite(v, f"{where}.{k}")) is not None), None)
    if isinstance(value, list | tuple) and value:
        try:  # a list of numbers or of [x, y] pairs: one vectorised test
            if np.isfinite(np.asarray(value, dtype=np.float64)).all():
                return None
        except (TypeError, ValueError):
            pass
        return next((w for i, v in enumerate(value) if (w := non_finite(v, f"{where}[{i}]")) is not None), None)
    return None


def require_finite(paths: list[dict[str, Any]]) -> None:
    """A 422 naming the first non-finite number of the routes, instead of a bare ``Infinity`` in the answer."""
    bad = non_finite(paths, "paths")
    if bad is not None:
        reason = f"the answer's {bad} is not a finite number: the problem's scale overflows (field size, speeds, step)"
        raise RequestValidationError([{"loc": ("body",), "msg": reason, "type": "not_finite"}])


def request_of(request: Request, body: BaseModel) -> dict[str, Any]:
    """What a route request asked, as its ``provenance`` hashes it: method, path and JSON body (not the format)."""
    return {"method": request.method, "path": request.url.path, "body": body.model_dump(mode="json")}


def route_document(
    routes: list[Route], fmt: RouteFormat, algorithm: str, echo: dict[str, Any] | None = None, provenance: dict[str, Any] | None = None
) -> Response:
    """The JSON answer (with the request's ``echo`` keys and ``provenance``), or the GeoJSON / GPX / RTZ document of
    the routes, which carries the ``provenance`` too.

    JSON is encoded here, not re-validated against ``PathsOut``: the routes are built by our own
    code in that shape, and validating a thousand points per route cost more than computing it.
    No format carries a bare ``Infinity`` or ``NaN``: a route whose numbers overflowed is a 422
    (the inputs are validated so that this cannot happen; this is the last line).
    """
    paths = [r.public for r in routes]
    require_finite(paths)
    try:
        content, media_type = render_routes(routes, fmt, algorithm, provenance=provenance, echo=echo)
    except InvalidInput as exc:
        raise RequestValidationError([{"loc": ("query", "format"), "msg": exc.reason, "type": "invalid_input"}]) from None
    return Response(content, media_type=media_type)
