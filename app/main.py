"""The FastAPI application: ``create_app()`` wires settings, storage, caches, routers, error
handlers and (optionally) the embedded worker, whose life is the app's lifespan."""

from __future__ import annotations

import logging
import threading
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

import anyio.to_thread
from fastapi import Depends, FastAPI
from fastapi_offline import FastAPIOffline

from app.api import errors
from app.api.middleware import BodyGuard, BodySizeLimit, json_depth
from app.api.routes import batches, fields, health, jobs
from app.api.security import ApiKeyGate, require_api_key
from app.services import heap
from app.services.demo import ensure_demo
from app.services.paths import RouteService
from app.settings import Settings, get_settings
from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade

log = logging.getLogger("flowroute")

WORKER_STOP_SECONDS = 4.0
"""Shutdown waits this long for the embedded worker to give its jobs back (SIGTERM to exit within 5 s)."""

MULTIPART_PATHS = frozenset({"/v1/fields"})
"""The only route that takes files (a NetCDF upload); every other write takes application/json."""


def create_app(settings: Settings | None = None, run_worker: bool | None = None) -> FastAPI:
    """The service. ``run_worker`` defaults to ``settings.embedded_worker``."""
    settings = settings or get_settings()
    with_worker = settings.embedded_worker if run_worker is None else run_worker

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        heap.limit_arenas()  # before the threadpool's threads exist: they share few arenas and reuse freed memory
        anyio.to_thread.current_default_thread_limiter().total_tokens = settings.api_threads
        json_depth(b"[]")  # compiles (or loads from numba's cache) the body scanner before the first request
        engine = make_engine(settings.database_url)
        upgrade(engine)
        sessions = make_session_factory(engine)
        if settings.demo_field:
            with sessions() as session:  # like a request's: the demo computes before it writes, in one transaction
                ensure_demo(session, settings)
        app.state.settings = settings
        app.state.sessions = sessions
        app.state.routes = RouteService(sessions, settings)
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
            log.info("shutting down")
            stop.set()
            if thread is not None:
                thread.join(timeout=WORKER_STOP_SECONDS)
            engine.dispose()
            log.info("shut down")

    # /docs and /redoc from Swagger UI and ReDoc files installed with the project (fastapi-offline), not a CDN.
    app = FastAPIOffline(
        static_url="/docs-assets",
        title="FlowRoute",
        version="1.0",
        description="Energy-efficient vessel routes through ocean currents, learned by reinforcement learning.",
        lifespan=lifespan,
    )
    errors.install(app)
    app.add_middleware(BodyGuard, multipart_paths=MULTIPART_PATHS)
    app.add_middleware(
        BodySizeLimit, max_body_bytes=settings.max_body_bytes, max_upload_bytes=settings.max_upload_bytes, multipart_paths=MULTIPART_PATHS
    )
    app.add_middleware(ApiKeyGate, keys=settings.api_key_set)  # outermost: no body is read for a write without a key
    app.include_router(health.router)
    for router in (fields.router, jobs.router, batches.router):
        app.include_router(router, dependencies=[Depends(require_api_key)], responses=errors.ERROR_RESPONSES)
    return app
