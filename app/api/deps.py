"""Annotated dependencies: the request's session, the settings, the route caches; the routes'
class, which ends the session's transaction in the endpoint's own call."""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.routing import APIRoute
from sqlalchemy.orm import Session

from app.services.paths import RouteService
from app.settings import Settings
from app.storage.unit_of_work import end_transaction


def get_session(request: Request) -> Iterator[Session]:
    """One session per request; routes commit what they change (``SessionRoute`` ends the rest)."""
    with request.app.state.sessions() as session:
        yield session


class SessionRoute(APIRoute):
    """A route whose session has no transaction open once its endpoint returns.

    FastAPI validates a sync endpoint's answer on the thread pool and closes the session only after
    that. On SQLite an open transaction, a read too, holds the process's write turn
    (app/storage/db.py), so in a burst that took every pool thread the answer waited for a thread
    while every thread waited for its turn: a deadlock until the 30 s timeouts (50 concurrent
    submissions in CI, about 30 of them answered 503). So the transaction ends in the endpoint's own call."""

    def __init__(self, path: str, endpoint: Callable[..., Any], **kwargs: Any) -> None:
        super().__init__(path, ending_transactions(endpoint), **kwargs)


def ending_transactions(endpoint: Callable[..., Any]) -> Callable[..., Any]:
    """``endpoint``, ending its sessions' transactions when it returns or raises (FastAPI reads the
    signature through ``__wrapped__``, so parameters and dependencies are the endpoint's own)."""
    if inspect.iscoroutinefunction(endpoint):

        @functools.wraps(endpoint)
        async def run_async(*args: Any, **kwargs: Any) -> Any:
            with _ending_transactions(kwargs):
                return await endpoint(*args, **kwargs)

        return run_async

    @functools.wraps(endpoint)
    def run(*args: Any, **kwargs: Any) -> Any:
        with _ending_transactions(kwargs):
            return endpoint(*args, **kwargs)

    return run


@contextmanager
def _ending_transactions(kwargs: dict[str, Any]) -> Iterator[None]:
    sessions = [value for value in kwargs.values() if isinstance(value, Session)]
    try:
        yield
    except BaseException:
        for session in sessions:
            end_transaction(session, failed=True)
        raise
    for session in sessions:
        end_transaction(session, failed=False)


def get_app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_routes(request: Request) -> RouteService:
    routes: RouteService = request.app.state.routes
    return routes


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
RoutesDep = Annotated[RouteService, Depends(get_routes)]
