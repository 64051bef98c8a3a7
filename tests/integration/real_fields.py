"""Helpers of the real-field API tests: an in-process uvicorn server and small current files.

The CMEMS tests replace ``copernicusmarine.open_dataset`` with pytest's ``monkeypatch``; a
subprocess server could only get that through a hook in the product, so these servers run
uvicorn in a thread of the test process: still a real HTTP server on a loopback port, with
the real app, storage and migrations. They run no worker (no Ray in the test process); the
training tests use the subprocess ``service`` of conftest.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import uvicorn

from app.main import create_app
from app.settings import Settings
from tests.integration.conftest import free_port
from tests.unit.currents_files import write_currents

BOX = [-45.5, -27.5, -44.5, -27.0]
"""Inside every file ``currents_file`` writes; its land node (-45, -27.25) is inside too."""
TIME = "2024-03-01T11:00:00Z"


@contextmanager
def in_process_server(**settings: Any) -> Iterator[str]:
    """The app (no worker, no demo field) served by uvicorn in a thread; yields its base URL."""
    port = free_port()
    app = create_app(Settings(demo_field=False, embedded_worker=False, **settings), run_worker=False)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, name="uvicorn-test", daemon=True)
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("the in-process server did not start")
        time.sleep(0.05)
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(30)


def currents_file(path: Path, **layout: Any) -> Path:
    """A small file in ``subset()``'s structure (or a variant via ``layout``) covering ``BOX``."""
    defaults: dict[str, Any] = {"lon_range": (-46.0, -44.0), "lat_range": (-28.0, -26.5), "land": [(-45.0, -27.25)]}
    return write_currents(path, **{**defaults, **layout})


def upload(client: httpx.Client, data: bytes, **form: str) -> httpx.Response:
    """POST /v1/fields as multipart: ``file`` plus the form fields (bbox and time by default)."""
    fields = {"source": "netcdf", "bbox": ",".join(map(str, BOX)), "time": TIME, **form}
    return client.post("/v1/fields", files={"file": ("currents.nc", data, "application/x-netcdf")}, data=fields)
