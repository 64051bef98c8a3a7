"""``flowroute viewer``: the map viewer in the browser, a client of a running FlowRoute API."""

from __future__ import annotations

import argparse
import json
import signal
import threading
from typing import Any


def cmd_viewer(args: argparse.Namespace) -> int:
    """Serve the viewer until SIGINT/SIGTERM; prints its URL as JSON so scripts can pick it up."""
    from frontend.app import start_viewer  # viser is only imported when the viewer is asked for

    handle = start_viewer(args.api, args.host, args.port)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    print(json.dumps({"viewer": handle.url, "api": args.api}), flush=True)
    try:
        stop.wait()
    finally:
        handle.stop()
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser("viewer", help="serve the map viewer (viser) for a running FlowRoute API")
    p.add_argument("--api", default="http://127.0.0.1:8000", help="base URL of the FlowRoute API (default: %(default)s)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default: %(default)s)")
    p.add_argument("--port", type=int, default=8080, help="port; viser moves to the next free one if taken (default: %(default)s)")
    p.set_defaults(handler=cmd_viewer)
