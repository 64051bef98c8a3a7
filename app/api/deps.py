"""Annotated dependencies: the request's session, the settings, the route caches."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.services.paths import RouteService
from app.settings import Settings


def get_session(request: Request) -> Iterator[Session]:
    """One session per request; routes commit what they change."""
    with request.app.state.sessions() as session:
        yield session


def get_app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def get_routes(request: Request) -> RouteService:
    routes: RouteService = request.app.state.routes
    return routes


SessionDep = Annotated[Session, Depends(get_session)]
SettingsDep = Annotated[Settings, Depends(get_app_settings)]
RoutesDep = Annotated[RouteService, Depends(get_routes)]
