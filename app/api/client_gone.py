"""Route work that stops when its HTTP client hangs up.

A long route query runs on the thread pool while the event loop watches the connection; once the
client is gone its ``CancelFlag`` is set (the searches look at it every few thousand expansions and
between starts and re-plans), so an abandoned query frees its thread within a fraction of a second
instead of searching on for minutes.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import TypeVar

from fastapi import Request
from fastapi.concurrency import run_in_threadpool

from app.domain.algorithms.cancel import CancelFlag
from app.domain.errors import Cancelled

log = logging.getLogger("flowroute.api")
T = TypeVar("T")

WATCH_SECONDS = 0.2
"""How often the connection is looked at while the work runs."""
CLIENT_CLOSED = 499
"""The status logged for an answer nobody reads (nginx's "client closed request")."""


class ClientGone(Exception):
    """The client hung up before its answer was ready; its work was stopped."""


async def unless_client_gone(request: Request, work: Callable[[CancelFlag], T], what: str) -> T:
    """``work(cancel)`` on the thread pool; if the client disconnects first, set ``cancel``, wait for the
    work to stop, log it and raise ``ClientGone`` (answered 499, which nobody reads)."""
    cancel = CancelFlag()
    task = asyncio.ensure_future(run_in_threadpool(work, cancel))
    started = time.monotonic()
    while True:
        done, _ = await asyncio.wait({task}, timeout=WATCH_SECONDS)
        if done:
            return task.result()
        if await request.is_disconnected():
            cancel.set()
            gone = time.monotonic()
            try:
                await task
            except Cancelled:
                pass
            else:  # it finished between two looks: nothing to stop
                return task.result()
            log.warning(
                "%s: the client is gone, its work stopped %.2f s later (after %.1f s)", what, time.monotonic() - gone, gone - started
            )
            raise ClientGone(what)
