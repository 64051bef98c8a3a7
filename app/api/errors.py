"""Errors to HTTP, once: InvalidInput -> 422 naming the field, NotFound -> 404, Conflict -> 409.

The 422 body has FastAPI's own validation shape, so clients read one format:
``{"detail": [{"loc": ["body", "obstacles", 0], "msg": "...", "type": "invalid_input"}]}``.
"""

from __future__ import annotations

import re

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app.domain.errors import InvalidInput
from app.services.errors import Conflict, NotFound

_PART = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def field_loc(field: str, where: str = "body") -> list[str | int]:
    """``"field.vortices[1].delta"`` -> ``["body", "field", "vortices", 1, "delta"]``."""
    loc: list[str | int] = [where]
    for name, index in _PART.findall(field):
        loc.append(int(index) if index else name)
    return loc


def invalid_input_response(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, InvalidInput)
    where = "query" if request.method in ("GET", "DELETE") else "body"
    return JSONResponse(
        status_code=422, content={"detail": [{"loc": field_loc(exc.field, where), "msg": exc.reason, "type": "invalid_input"}]}
    )


def validation_response(_request: Request, exc: Exception) -> JSONResponse:
    """Pydantic's errors without the offending input (which may be NaN, and JSON has no NaN)."""
    assert isinstance(exc, RequestValidationError)
    detail = [{"loc": list(e["loc"]), "msg": e["msg"], "type": e["type"]} for e in exc.errors()]
    return JSONResponse(status_code=422, content={"detail": detail})


def not_found_response(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=404, content={"detail": str(exc)})


def conflict_response(_request: Request, exc: Exception) -> JSONResponse:
    return JSONResponse(status_code=409, content={"detail": str(exc)})


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, validation_response)
    app.add_exception_handler(InvalidInput, invalid_input_response)
    app.add_exception_handler(NotFound, not_found_response)
    app.add_exception_handler(Conflict, conflict_response)
