"""The FastAPI application: ``create_app()`` wires settings, storage, caches, routers, error
handlers and (optionally) the embedded worker, whose life is the app's lifespan."""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI

from app.api import errors
from app.api.middleware import BodySizeLimit
from app.api.routes import batches, fields, health, jobs
from app.api.security import require_api_key
from app.services.demo import ensure_demo
from app.services.paths import RouteService
from app.settings import Settings, get_settings
from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade

log = logging.getLogger("flowroute")


def create_app(settings: Settings | None = None, run_worker: bool | None = None) -> FastAPI:
    """The service. ``run_worker`` defaults to ``settings.embedded_worker``."""
    settings = settings or get_settings()
    with_worker = settings.embedded_worker if run_worker is None else run_worker

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        engine = make_engine(settings.database_url)
        upgrade(engine)
        sessions = make_session_factory(engine)
        if settings.demo_field:
            with sessions.begin() as session:
                ensure_demo(session, settings)
        app.state.settings = settings
        app.state.sessions = sessions
        app.state.routes = RouteService(sessions, settings.cache_size, settings.max_starts)
        stop = threading.Event()
        thread = None
        if with_worker:
            from workers.runner import Worker  # Ray is imported only where a worker runs

            worker = Worker(settings, sessions)
            thread = threading.Thread(target=worker.run, args=(stop,), name="flowroute-worker", daemon=True)
            thread.start()
            log.info("embedded worker %s started", worker.id)
        try:
            yield
        finally:
            stop.set()
            if thread is not None:
                thread.join(timeout=30)
            engine.dispose()

    app = FastAPI(
        title="FlowRoute",
        version="1.0",
        description="Energy-efficient vessel routes through ocean currents, learned by reinforcement learning.",
        lifespan=lifespan,
    )
    errors.install(app)
    app.add_middleware(BodySizeLimit, max_body_bytes=settings.max_body_bytes, max_upload_bytes=settings.max_upload_bytes)
    app.include_router(health.router)
    for router in (fields.router, jobs.router, batches.router):
        app.include_router(router, dependencies=[Depends(require_api_key)], responses=errors.ERROR_RESPONSES)
    return app
