"""Errors to HTTP, once: InvalidInput -> 422 naming the field, NotFound -> 404, Conflict -> 409,
a lost database connection -> 503 ``{"detail": {"code": "database_unavailable", "message"}}`` (the client may retry),
a CMEMS ``ServiceUnavailable`` -> 503 (504 for ``cmems_timeout``) with ``{"detail": {"code", "message"}}``.

The 422 body has FastAPI's own validation shape, so clients read one format:
``{"detail": [{"loc": ["body", "obstacles", 0], "msg": "...", "type": "invalid_input"}]}``.
"""

from __future__ import annotations

import logging
import re

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel
from sqlalchemy import exc as sa_exc

from app.adapters.cmems_errors import TIMEOUT, ServiceUnavailable
from app.api.client_gone import CLIENT_CLOSED, ClientGone
from app.domain.errors import InvalidInput
from app.services.errors import Conflict, NotFound

log = logging.getLogger("flowroute.api")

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


class Message(BaseModel):
    """An error answer other than a validation error."""

    detail: str


class Problem(BaseModel):
    """One reason a request was refused: where (``loc``), why (``msg``), which kind (``type``)."""

    loc: list[str | int]
    msg: str
    type: str


class ValidationProblems(BaseModel):
    """The 422 body of every refusal, pydantic's own or ours (``invalid_input``, ``too_large``)."""

    detail: list[Problem]


class ServiceProblem(BaseModel):
    code: str
    message: str


class ServiceDown(BaseModel):
    """A dependency (the database, CMEMS) cannot serve the request now: ``code`` says which and why,
    ``message`` what to set or do; the client may retry after ``Retry-After`` s when it is sent."""

    detail: ServiceProblem


RETRY_AFTER_S = 2

ERROR_RESPONSES: dict[int | str, dict[str, object]] = {
    401: {"model": Message, "description": "API keys are configured and X-API-Key is missing (writes only)"},
    422: {"model": ValidationProblems, "description": "a value is unusable or a size cap is exceeded: loc names the field"},
    403: {"model": Message, "description": "X-API-Key is not a configured key (writes only)"},
    404: {"model": Message, "description": "no such field, job or batch"},
    409: {"model": Message, "description": "the resource's state does not allow this yet"},
    503: {"model": ServiceDown, "description": "the database (or CMEMS) is unreachable; retry later"},
}
"""Documented on every /v1 route so clients (and schema fuzzers) know every answer they may get."""


def database_unavailable_response(request: Request, exc: Exception) -> JSONResponse:
    """The database went away (restart, failover, network): 503, never 500, so clients retry.
    The client learns only the exception's class; the log has its message."""
    reason = type(getattr(exc, "orig", None) or exc).__name__
    log.warning("503 database_unavailable on %s %s: %s", request.method, request.url.path, getattr(exc, "orig", None) or exc)
    return JSONResponse(
        status_code=503,
        content={"detail": {"code": "database_unavailable", "message": f"the database is unavailable ({reason}); retry shortly"}},
        headers={"Retry-After": str(RETRY_AFTER_S)},
    )


def service_unavailable_response(_request: Request, exc: Exception) -> JSONResponse:
    """CMEMS credentials missing/invalid, unreachable, updating: 503; a fetch past its deadline: 504."""
    assert isinstance(exc, ServiceUnavailable)
    headers = {} if exc.retry_after is None else {"Retry-After": str(round(exc.retry_after))}
    return JSONResponse(
        status_code=504 if exc.code == TIMEOUT else 503,
        content={"detail": {"code": exc.code, "message": exc.message}},
        headers=headers,
    )


def unstorable_response(request: Request, exc: Exception) -> JSONResponse:
    """A value the database refuses (too long for its column, a character it cannot store): the
    request's fault, so 422, never 500. The checks before storing name the field; this is the net."""
    reason = type(getattr(exc, "orig", None) or exc).__name__
    where = "query" if request.method in ("GET", "DELETE") else "body"
    detail = [{"loc": [where], "msg": f"a value cannot be stored ({reason}): too long, or a character the database refuses", "type": "unstorable"}]
    return JSONResponse(status_code=422, content={"detail": detail})


def client_gone_response(request: Request, exc: Exception) -> Response:
    """The client hung up and its work was stopped: an empty 499 (logged; nobody reads it)."""
    return Response(status_code=CLIENT_CLOSED)


def install(app: FastAPI) -> None:
    app.add_exception_handler(RequestValidationError, validation_response)
    app.add_exception_handler(ClientGone, client_gone_response)
    app.add_exception_handler(InvalidInput, invalid_input_response)
    app.add_exception_handler(NotFound, not_found_response)
    app.add_exception_handler(Conflict, conflict_response)
    app.add_exception_handler(ServiceUnavailable, service_unavailable_response)
    app.add_exception_handler(sa_exc.DataError, unstorable_response)
    for lost in (sa_exc.OperationalError, sa_exc.InterfaceError, sa_exc.TimeoutError):
        app.add_exception_handler(lost, database_unavailable_response)
