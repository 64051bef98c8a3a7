"""Liveness and readiness probes."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.api.deps import SessionDep, SessionRoute, SettingsDep
from app.services.health import readiness

router = APIRouter(tags=["health"], route_class=SessionRoute)


@router.get("/healthz")
def healthz() -> dict[str, str]:
    """The process answers."""
    return {"status": "ok"}


@router.get("/readyz", responses={503: {"description": "database or worker pool unreachable"}})
def readyz(session: SessionDep, settings: SettingsDep) -> Any:
    """Ready when the database answers and at least one worker has a fresh heartbeat; a worker whose Ray does not
    start is not counted, and the 503 says why (``reason``, as its queued jobs' ``error`` does)."""
    try:
        workers, waiting = readiness(session, settings.stale_seconds)
    except Exception as exc:
        return JSONResponse(status_code=503, content={"status": "unavailable", "database": f"error: {type(exc).__name__}", "workers": 0})
    if workers == 0:
        reason = waiting or f"no worker has sent a heartbeat in the last {settings.stale_seconds:g} s"
        return JSONResponse(status_code=503, content={"status": "unavailable", "database": "ok", "workers": 0, "reason": reason})
    return {"status": "ready", "database": "ok", "workers": workers}
