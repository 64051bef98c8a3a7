"""``flowroute serve | worker | db upgrade``: the service from a shell."""

from __future__ import annotations

import argparse
import logging
import os
import secrets
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

from pydantic import SecretStr


def _logging() -> None:
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # the viewer polls the API every 2 s


def cmd_serve(args: argparse.Namespace) -> int:
    """API + embedded worker + viewer; migrations run in the app's start-up; SIGTERM shuts down cleanly.

    The viewer is a thin HTTP client of this API, started first (it retries until the API answers)
    and stopped after uvicorn returns.
    """
    import uvicorn

    from app.main import create_app

    _logging()
    from app.settings import get_settings  # pydantic-settings loads only for these commands

    settings = get_settings()
    viewer = None
    if settings.viewer and not args.no_viewer:
        from frontend.app import start_viewer

        if settings.api_key_set and settings.viewer_api_key is None:  # the viewer's POSTs (routes) need a key too
            settings = settings.model_copy(update={"viewer_api_key": SecretStr(secrets.token_urlsafe(32))})
        key = None if settings.viewer_api_key is None else settings.viewer_api_key.get_secret_value()
        api_host = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
        viewer = start_viewer(
            f"http://{api_host}:{args.port}", host=args.host, port=args.viewer_port or settings.viewer_port, api_key=key if settings.api_key_set else None
        )
        logging.getLogger("flowroute.serve").info("viewer on %s", viewer.url)
    try:
        with _stop_signals_end_cleanly():
            uvicorn.run(
                create_app(settings), host=args.host, port=args.port, log_level="warning", access_log=False, timeout_graceful_shutdown=1,
                timeout_keep_alive=settings.keep_alive_seconds,
            )  # fmt: skip
    finally:
        if viewer is not None:
            viewer.stop()
    _exit_now()


class _Stopped(Exception):
    """SIGTERM or SIGINT, after uvicorn's own graceful shutdown."""


@contextmanager
def _stop_signals_end_cleanly() -> Iterator[None]:
    """A SIGTERM or SIGINT that uvicorn has served by shutting down ends `serve` with status 0.

    uvicorn restores the handlers it found and raises the signal again once it has shut down;
    with the default handlers in place a SIGTERM then killed the process (status -15, where the
    docs promise 0). The handlers it finds are these, which end the run instead.
    """

    def stopped(_signum: int, _frame: Any) -> None:
        raise _Stopped

    previous = {sig: signal.signal(sig, stopped) for sig in (signal.SIGTERM, signal.SIGINT)}
    try:
        yield
    except _Stopped:
        pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _exit_now() -> NoReturn:
    """Exit as soon as our own shutdown is done (jobs released, Ray stopped, database closed).

    Interpreter finalisation would then run Ray's atexit hooks and join its threads, which wait
    on processes the same group signal already stopped: seconds for nothing (issue 11).
    """
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def cmd_worker(args: argparse.Namespace) -> int:
    """A standalone worker on the same database; SIGTERM/SIGINT stop it after giving its jobs back."""
    from app.storage.db import make_engine, make_session_factory
    from workers.runner import Worker

    _logging()
    from app.settings import get_settings  # pydantic-settings loads only for these commands

    settings = get_settings()
    if args.slots:
        settings = settings.model_copy(update={"worker_slots": args.slots})
    engine = make_engine(settings.database_url)
    stop = threading.Event()

    def _stop(_signum: int, _frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    worker = Worker(settings, make_session_factory(engine))
    logging.getLogger("flowroute.worker").info("worker %s on %s", worker.id, engine.url.render_as_string(hide_password=True))
    worker.run(stop)
    engine.dispose()
    _exit_now()


def cmd_db_upgrade(args: argparse.Namespace) -> int:
    from app.settings import get_settings
    from app.storage.db import make_engine
    from app.storage.migrate import upgrade

    engine = make_engine(get_settings().database_url)
    upgrade(engine, args.revision)
    engine.dispose()
    print(f"database at {args.revision}: {engine.url.render_as_string(hide_password=True)}")
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("serve", help="run the HTTP API with an embedded worker and the map viewer")
    p.add_argument("--host", default="127.0.0.1", help="interface of the API and the viewer")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--viewer-port", type=int, default=0, help="viewer port (default FLOWROUTE_VIEWER_PORT, 8080)")
    p.add_argument("--no-viewer", action="store_true", help="do not start the viewer (also FLOWROUTE_VIEWER=false)")
    p.set_defaults(handler=cmd_serve)

    p = sub.add_parser("worker", help="run a standalone training worker")
    p.add_argument("--slots", type=int, default=0, help="jobs at once (default FLOWROUTE_WORKER_SLOTS)")
    p.set_defaults(handler=cmd_worker)

    p = sub.add_parser("db", help="database administration")
    db = p.add_subparsers(dest="db_command", required=True)
    up = db.add_parser("upgrade", help="apply the migrations")
    up.add_argument("revision", nargs="?", default="head")
    up.set_defaults(handler=cmd_db_upgrade)
