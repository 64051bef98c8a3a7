"""A throwaway FlowRoute service and a headless browser, for the browser tests and the screenshot script
(test tooling: it lives with the tests, not in the viewer package).

``Sandbox`` runs the real ``flowroute serve`` as a subprocess on a temporary SQLite file and
seeds it over HTTP only (a field from a scenario file, trained jobs), so what the viewer shows
in a test is what it shows a user. ``launch_chromium`` opens the Debian Chromium (never a
downloaded browser) with software WebGL, the flags ``docs/viewer.md`` explains.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import httpx
import numpy as np

CHROMIUM = "/usr/bin/chromium"
CANVAS = 'canvas[data-engine^="three.js"]'
"""The viewer's three.js canvas (the page has three canvases)."""
CHROME_ARGS = [
    "--no-sandbox",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
T = TypeVar("T")


def wait_for(check: Callable[[], T | None], timeout: float, what: str, interval: float = 0.2) -> T:
    """Poll ``check`` until it returns something truthy; raise with ``what`` on timeout."""
    deadline = time.monotonic() + timeout
    while True:
        value = check()
        if value:
            return value
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Sandbox:
    """``flowroute serve`` on a free port with its own SQLite file, no demo field, and an HTTP client.

    Its worker starts its own local Ray for its first job, or joins the Ray head at ``ray_address``
    (the test session's, ``tests/integration/conftest.py``: a local Ray takes 10-15 s to start on 2 cores).
    """

    def __init__(self, log_path: Path | None = None, ray_address: str | None = None) -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="frv-")  # short: Ray puts unix sockets under it
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        env = {
            **os.environ,
            "DATABASE_URL": f"sqlite:///{self._tmp.name}/flowroute.db",
            "FLOWROUTE_DEMO_FIELD": "false",
            "FLOWROUTE_DEMO_JOB": "false",
            "FLOWROUTE_VIEWER": "false",  # the tests start their own viewer
        }
        if ray_address is not None:
            env["RAY_ADDRESS"] = ray_address
        else:
            # Ray's own temp dir: otherwise the worker's ray.init() finds another local Ray (another
            # service or test on the machine) through /tmp/ray and tries to join it.
            env["RAY_TMPDIR"] = self._tmp.name
            env.pop("RAY_ADDRESS", None)
        log = open(log_path or Path(self._tmp.name) / "serve.log", "wb")  # noqa: SIM115 - lives as long as the process
        self._log = log
        self.process = subprocess.Popen(
            [str(Path(sys.executable).with_name("flowroute")), "serve", "--host", "127.0.0.1", "--port", str(self.port)],
            env=env,
            stdout=log,
            stderr=subprocess.STDOUT,
            cwd=Path(__file__).resolve().parents[2],
        )
        self.http = httpx.Client(base_url=self.url, timeout=60.0)
        try:
            wait_for(self._healthy, 120.0, f"flowroute serve at {self.url} (log: {log.name})")
        except BaseException:
            self.close()
            raise

    def _healthy(self) -> bool:
        if self.process.poll() is not None:
            raise RuntimeError(f"flowroute serve exited with {self.process.returncode}; log: {self._log.name}")
        try:
            return self.http.get("/healthz").status_code == 200
        except httpx.HTTPError:
            return False

    def create_field(self, scenario: Path) -> tuple[dict[str, Any], dict[str, Any]]:
        """POST the scenario's field; returns (FieldPublic, the scenario) so callers get its goal and obstacles."""
        spec = json.loads(scenario.read_text())
        body = {"source": "lamb", "name": spec.get("name"), "bounds": spec["bounds"], "vortices": spec["vortices"]}
        response = self.http.post("/v1/fields", json=body)
        response.raise_for_status()
        return response.json(), spec

    def train(self, field_id: str, spec: dict[str, Any], runs: list[dict[str, Any]], timeout: float = 300.0) -> list[dict[str, Any]]:
        """Submit one job per ``runs`` entry (algorithm, reward, episodes, seed) and wait until all succeed."""
        ids = []
        for run in runs:
            body = {"field_id": field_id, "goal": spec["goal"], "obstacles": spec.get("obstacles", []), **run}
            response = self.http.post("/v1/jobs", json=body)
            response.raise_for_status()
            ids.append(response.json()["id"])
        return self._wait(ids, timeout)

    def train_batch(self, field_id: str, spec: dict[str, Any], batch: dict[str, Any], timeout: float = 300.0) -> list[dict[str, Any]]:
        """Submit a batch (algorithms x rewards x seeds) and wait until all its jobs succeed."""
        body = {"field_id": field_id, "goal": spec["goal"], "obstacles": spec.get("obstacles", []), **batch}
        response = self.http.post("/v1/batches", json=body)
        response.raise_for_status()
        return self._wait(response.json()["job_ids"], timeout)

    def _wait(self, ids: list[str], timeout: float) -> list[dict[str, Any]]:
        def finished() -> list[dict[str, Any]] | None:
            jobs = [self.http.get(f"/v1/jobs/{i}").json() for i in ids]
            if failed := [j for j in jobs if j["status"] in ("failed", "cancelled")]:
                raise RuntimeError(f"training failed: {failed[0].get('error')}")
            return jobs if all(j["status"] == "succeeded" for j in jobs) else None

        return wait_for(finished, timeout, f"{len(ids)} training jobs", interval=0.25)

    def close(self) -> None:
        self.http.close()
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self._log.close()
        self._tmp.cleanup()


JET_TIMES = ("2024-03-01T00:00:00Z", "2024-03-02T00:00:00Z", "2024-03-03T00:00:00Z")
JET_LATS = (-27.7, -27.25, -26.8)
"""Where the jet of ``jet_currents`` runs at each of its times: it moves north by half the box a day."""
JET_UPLOAD = {
    "source": "netcdf",
    "name": "moving jet",
    "bbox": "-45.9,-27.9,-44.1,-26.6",
    "time_start": JET_TIMES[0],
    "time_end": JET_TIMES[-1],
}
"""The multipart form that uploads the whole file (all three times) as one field."""


def jet_currents(path: Path) -> Path:
    """A small NetCDF (time, lat, lon) of surface currents whose picture changes with time: an eastward jet
    (1 m/s at its axis, 0.05 m/s off it) at latitude ``JET_LATS[k]`` on day ``k``."""
    import pandas as pd
    import xarray as xr

    lon = np.round(np.arange(-46.0, -44.0 + 1e-9, 1 / 12), 6)
    lat = np.round(np.arange(-28.0, -26.5 + 1e-9, 1 / 12), 6)
    u = np.stack([np.broadcast_to(0.05 + 0.95 * np.exp(-(((lat - c) / 0.15) ** 2))[:, None], (lat.size, lon.size)) for c in JET_LATS])
    v = np.zeros_like(u)
    dims = ["time", "latitude", "longitude"]
    attrs = {"units": "m s-1"}
    ds = xr.Dataset(
        {
            "uo": (dims, u.astype("float32"), {**attrs, "standard_name": "eastward_sea_water_velocity"}),
            "vo": (dims, v.astype("float32"), {**attrs, "standard_name": "northward_sea_water_velocity"}),
        },
        coords={
            "time": ("time", pd.to_datetime([t.rstrip("Z") for t in JET_TIMES]).values, {"standard_name": "time", "axis": "T"}),
            "latitude": ("latitude", lat.astype("float32"), {"standard_name": "latitude", "units": "degrees_north"}),
            "longitude": ("longitude", lon.astype("float32"), {"standard_name": "longitude", "units": "degrees_east"}),
        },
    )
    encoding: dict[str, dict[str, Any]] = {"time": {"units": "hours since 1950-01-01", "dtype": "float64"}}
    encoding.update({c: {"_FillValue": None} for c in ("latitude", "longitude")})
    ds.to_netcdf(path, engine="h5netcdf", encoding=encoding)
    return path


def launch_chromium(playwright: Any) -> Any:
    """The system Chromium, headless, software WebGL through SwiftShader."""
    return playwright.chromium.launch(executable_path=CHROMIUM, headless=True, args=CHROME_ARGS)


def open_viewer(browser: Any, url: str, width: int = 1600, height: int = 900, timeout_ms: int = 30_000) -> Any:
    """A page on the viewer, returned once the three.js canvas and the GUI (sent over the websocket) are there."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_selector(CANVAS, timeout=timeout_ms)
    page.get_by_text("Clear starts").wait_for(timeout=timeout_ms)
    close_toast(page)
    return page


def close_toast(page: Any, timeout_ms: int = 5_000) -> None:
    """SwiftShader makes viser raise a "Software WebGL rendering detected" toast over the map; close it."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    toast = page.locator(".mantine-Notification-root", has_text="Software WebGL")
    try:
        toast.wait_for(timeout=timeout_ms)
        toast.locator("button").first.click()
        toast.wait_for(state="detached", timeout=timeout_ms)
    except PlaywrightTimeout:
        pass  # no toast on this machine (hardware WebGL)


def world_to_pixel(camera: Any, point: Any, canvas: tuple[float, float]) -> tuple[float, float]:
    """Project a scene point with a viser client's camera to CSS pixels of the canvas (OpenCV camera convention).

    ``canvas`` is the canvas's CSS (width, height) (``canvas_size``), not ``camera.image_width/height``:
    those are drawing-buffer pixels, CSS pixels times the renderer's DPR, which viser lowers to 0.75
    once software WebGL has drawn slowly for a few seconds (so after some tests, not before the first).
    """
    import viser.transforms as tf

    width, height = canvas
    rotation = tf.SO3(np.asarray(camera.wxyz)).as_matrix()
    pc = rotation.T @ (np.asarray(point, dtype=np.float64) - np.asarray(camera.position))
    f = (height / 2) / np.tan(camera.fov / 2)
    return float(f * pc[0] / pc[2] + width / 2), float(f * pc[1] / pc[2] + height / 2)


def canvas_size(page: Any) -> tuple[float, float]:
    """The three.js canvas's CSS (width, height); it sits at the page's top left (the panel is docked right)."""
    box = page.locator(CANVAS).bounding_box()
    assert box is not None and box["x"] == box["y"] == 0, box
    return float(box["width"]), float(box["height"])
