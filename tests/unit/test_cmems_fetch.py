"""CMEMS fetch: the real code with only ``copernicusmarine.open_dataset`` replaced by a local file.

No test touches the network: the fake opens a NetCDF written in ``subset()``'s structure and
applies the toolbox's selection (nearest time, nearest depth, box "outside"); the offline
subprocess test makes name resolution fail inside the process before anything is sent.
"""

from __future__ import annotations

import base64
import json
import os
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import xarray as xr

from app.adapters.cmems import fetch_cmems, load_cmems_field
from app.adapters.cmems_errors import ServiceUnavailable
from app.domain.cmems import SURFACE_DEPTH, CmemsRequest
from app.domain.errors import InvalidInput
from tests.unit.currents_files import write_currents

REPO = Path(__file__).resolve().parents[2]
BOX = (-45.5, -27.5, -44.5, -27.0)


@pytest.fixture(autouse=True)
def no_credentials(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Nothing from the developer's machine: no env credentials, an empty HOME."""
    for name in ("COPERNICUSMARINE_SERVICE_USERNAME", "COPERNICUSMARINE_SERVICE_PASSWORD", "COPERNICUS_MARINE_SERVICE_USERNAME", "COPERNICUS_MARINE_SERVICE_PASSWORD"):
        monkeypatch.delenv(name, raising=False)
    home = tmp_path / "home"
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.setenv("COPERNICUSMARINE_CREDENTIALS_DIRECTORY", str(home / ".copernicusmarine"))


class FakeToolbox:
    """``open_dataset`` over a local file, recording each call's arguments."""

    def __init__(self, source: Path, result: Any = "select", delay: float = 0.0) -> None:
        self.source = source
        self.result = result
        self.delay = delay
        self.calls: list[dict[str, Any]] = []

    def __call__(self, **kwargs: Any) -> xr.Dataset | None:
        self.calls.append(kwargs)
        time.sleep(self.delay)
        if isinstance(self.result, BaseException):
            raise self.result
        if self.result is None:
            return None
        ds = xr.open_dataset(self.source)
        t0, t1 = (np.datetime64(kwargs[k].replace(tzinfo=None)) for k in ("start_datetime", "end_datetime"))
        if t0 == t1:
            ds = ds.sel(time=[t0], method="nearest")
        else:  # "outside" widens a range to the steps bracketing it (none past the data's ends)
            times = ds.time.values
            first = max(0, int(np.searchsorted(times, t0, side="right")) - 1)
            ds = ds.isel(time=slice(first, max(first + 1, int(np.searchsorted(times, t1, side="left")) + 1)))
        ds = ds.sel(depth=[kwargs["minimum_depth"]], method="nearest")
        lon, lat = ds.longitude.values, ds.latitude.values
        i0 = max(0, int(np.searchsorted(lon, kwargs["minimum_longitude"] + 1e-6)) - 1)
        i1 = int(np.searchsorted(lon, kwargs["maximum_longitude"] - 1e-6)) + 1
        j0 = max(0, int(np.searchsorted(lat, kwargs["minimum_latitude"] + 1e-6)) - 1)
        j1 = int(np.searchsorted(lat, kwargs["maximum_latitude"] - 1e-6)) + 1
        ds = ds[kwargs["variables"]].isel(longitude=slice(i0, i1), latitude=slice(j0, j1))
        ds.attrs["copernicusmarine_version"] = "2.5.0"
        return ds


@pytest.fixture
def source(tmp_path: Path) -> Path:
    return write_currents(tmp_path / "store.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0), land=[(-45.0, -27.25)])


@pytest.fixture
def toolbox(monkeypatch: pytest.MonkeyPatch, source: Path) -> FakeToolbox:
    import copernicusmarine

    fake = FakeToolbox(source)
    monkeypatch.setattr(copernicusmarine, "open_dataset", fake)
    return fake


def request(**overrides: Any) -> CmemsRequest:
    values: dict[str, Any] = {"bbox": BOX, "time": "2024-03-01T11:10:00Z"}
    values.update(overrides)
    return CmemsRequest(**values)


def test_fetch_writes_the_cache_once_and_passes_the_toolbox_a_strict_request(toolbox: FakeToolbox, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    path = fetch_cmems(request(), cache, username="alice", password="secret")
    assert path == request().cache_path(cache) and path.is_file()
    assert not list(path.parent.glob("*.tmp"))
    (call,) = toolbox.calls
    assert call["dataset_id"] == "cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"
    assert call["variables"] == ["uo", "vo"]
    assert call["start_datetime"] == call["end_datetime"] == datetime.fromisoformat("2024-03-01T11:00:00+00:00")
    assert call["minimum_depth"] == call["maximum_depth"] == SURFACE_DEPTH
    assert call["coordinates_selection_method"] == "outside"
    assert (call["username"], call["password"]) == ("alice", "secret")
    assert (call["minimum_longitude"], call["maximum_longitude"]) == (-45.5, -44.5)
    # The same request (and one that snaps to the same key) is served from disk.
    assert fetch_cmems(request(), cache, username="alice", password="secret") == path
    assert fetch_cmems(request(bbox=(-45.49, -27.45, -44.52, -27.01), time="2024-03-01T10:50Z"), cache, username="a", password="b") == path
    assert len(toolbox.calls) == 1
    with xr.open_dataset(path) as cached:
        assert cached.attrs["flowroute_dataset_id"] == "cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"
        assert cached.uo.dtype == np.float32


def test_load_gives_the_field_cut_to_the_box_with_metadata(toolbox: FakeToolbox, tmp_path: Path) -> None:
    (field, meta), path = load_cmems_field(request(), tmp_path, username="a", password="b")
    assert path.is_file() and path.is_relative_to(tmp_path / "cmems")
    assert meta.source == "cmems:cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"
    assert meta.dataset_id == "cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"
    assert meta.time == datetime(2024, 3, 1, 11) and meta.depth == pytest.approx(0.494025, abs=1e-5)
    assert meta.shape == (7, 13) and meta.land_fraction == pytest.approx(1 / 91)
    assert meta.attributes["copernicusmarine_version"] == "2.5.0"
    assert field.geo is not None and field.geo.lon0 == pytest.approx(-45.0)


def test_cache_key_parts() -> None:
    base = request()
    assert base.cache_key == request(time="2024-03-01T11:29Z").cache_key  # same hour step
    assert base.cache_key == request(bbox=(-45.45, -27.45, -44.55, -27.05)).cache_key  # same snapped box
    different = [
        request(time="2024-03-01T11:31Z"),
        request(bbox=(-45.6, -27.5, -44.5, -27.0)),
        request(depth=5.0),
        request(dataset_version="202406"),
        request(variables=("uo", "vo", "zos")),
        request(dataset_id="cmems_mod_glo_phy-cur_anfc_0.083deg_P1D-m"),
    ]
    assert len({base.cache_key, *(r.cache_key for r in different)}) == 1 + len(different)
    assert request(dataset_id="cmems_mod_glo_phy-cur_anfc_0.083deg_P1D-m", time="2024-03-01T11:10Z").fetch_time == datetime(2024, 3, 1)


def test_credentials_missing_fails_fast_without_calling_the_toolbox(toolbox: FakeToolbox, tmp_path: Path) -> None:
    started = time.monotonic()
    with pytest.raises(ServiceUnavailable) as err:
        fetch_cmems(request(), tmp_path)
    assert time.monotonic() - started < 1.0
    assert err.value.code == "cmems_credentials_missing"
    assert "COPERNICUSMARINE_SERVICE_USERNAME" in err.value.message and "credentials file" in err.value.message
    assert toolbox.calls == []


def test_credentials_from_the_environment_and_from_the_toolbox_file(toolbox: FakeToolbox, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_USERNAME", "env-user")
    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_PASSWORD", "env-pass")
    fetch_cmems(request(), tmp_path / "a")
    monkeypatch.delenv("COPERNICUSMARINE_SERVICE_USERNAME")
    monkeypatch.delenv("COPERNICUSMARINE_SERVICE_PASSWORD")
    folder = Path(os.environ["COPERNICUSMARINE_CREDENTIALS_DIRECTORY"])
    folder.mkdir()
    ini = "[credentials]\nusername=file-user\npassword=file-pass\n"
    (folder / ".copernicusmarine-credentials").write_bytes(base64.b64encode(ini.encode()))
    fetch_cmems(request(), tmp_path / "b")
    assert [(c["username"], c["password"]) for c in toolbox.calls] == [("env-user", "env-pass"), ("file-user", "file-pass")]


def _toolbox_errors() -> list[tuple[BaseException | None, type[Exception], str]]:
    import copernicusmarine as cm
    import requests

    return [
        (cm.InvalidUsernameOrPassword("Learn how to recover your credentials"), ServiceUnavailable, "cmems_credentials_invalid"),
        (cm.CouldNotConnectToAuthenticationSystem(), ServiceUnavailable, "cmems_unreachable"),
        (requests.exceptions.ConnectionError("Name or service not known"), ServiceUnavailable, "cmems_unreachable"),
        (cm.DatasetNotFound("cmems_nope"), InvalidInput, "dataset_id"),
        (cm.CoordinatesOutOfDatasetBounds("Some requested coordinates are out of the dataset bounds: longitude"), InvalidInput, "bbox"),
        (cm.CoordinatesOutOfDatasetBounds("Some of your subset selection [2030-01-01] for the time dimension exceed"), InvalidInput, "time"),
        (None, ServiceUnavailable, "cmems_credentials_missing"),
        (RuntimeError("boom"), ServiceUnavailable, "cmems_failed"),
    ]


@pytest.mark.parametrize("case", range(8))
def test_toolbox_failures_are_typed_and_nothing_is_cached(case: int, monkeypatch: pytest.MonkeyPatch, source: Path, tmp_path: Path) -> None:
    import copernicusmarine

    error, kind, code = _toolbox_errors()[case]
    monkeypatch.setattr(copernicusmarine, "open_dataset", FakeToolbox(source, result=error))
    with pytest.raises(kind) as err:
        fetch_cmems(request(), tmp_path / "cache", username="a", password="b")
    assert (err.value.code if isinstance(err.value, ServiceUnavailable) else err.value.field) == code  # type: ignore[attr-defined]
    assert not list((tmp_path / "cache").rglob("*.nc"))


def test_a_hanging_toolbox_hits_the_deadline(monkeypatch: pytest.MonkeyPatch, source: Path, tmp_path: Path) -> None:
    import copernicusmarine

    monkeypatch.setattr(copernicusmarine, "open_dataset", FakeToolbox(source, delay=5.0))
    started = time.monotonic()
    with pytest.raises(ServiceUnavailable) as err:
        fetch_cmems(request(), tmp_path / "cache", username="a", password="b", deadline_s=0.5)
    assert err.value.code == "cmems_timeout" and time.monotonic() - started < 2.0
    assert not list((tmp_path / "cache").rglob("*.nc"))


def test_time_outside_the_dataset_is_refused_not_cached(toolbox: FakeToolbox, tmp_path: Path) -> None:
    # Like the toolbox, the fake silently serves the last step (2024-03-01T12) for a later time.
    with pytest.raises(InvalidInput) as err:
        fetch_cmems(request(time="2024-03-02T12:00Z"), tmp_path / "cache", username="a", password="b")
    assert err.value.field == "time"
    assert not list((tmp_path / "cache").rglob("*.nc"))


def test_region_outside_the_data_and_all_land(toolbox: FakeToolbox, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(InvalidInput) as err:
        fetch_cmems(request(bbox=(-42.5, -27.5, -41.5, -27.0)), tmp_path / "cache", username="a", password="b")
    assert err.value.field == "bbox"
    import copernicusmarine

    land = write_currents(tmp_path / "land.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0), land_west_of=-43.0)
    monkeypatch.setattr(copernicusmarine, "open_dataset", FakeToolbox(land))
    with pytest.raises(InvalidInput, match="all land"):
        fetch_cmems(request(), tmp_path / "cache", username="a", password="b")
    assert not list((tmp_path / "cache").rglob("*.nc"))


def test_too_large_or_malformed_requests_fail_before_any_call(toolbox: FakeToolbox, tmp_path: Path) -> None:
    with pytest.raises(InvalidInput) as err:
        fetch_cmems(request(bbox=(-60, -40, 0, 20)), tmp_path, username="a", password="b")
    assert err.value.field == "bbox"
    for bad, field in (({"time": "soon"}, "time"), ({"depth": -3.0}, "depth"), ({"dataset_id": "../etc"}, "dataset_id"), ({"bbox": (1, 2, 3)}, "bbox")):
        with pytest.raises(InvalidInput) as err:
            request(**bad)
        assert err.value.field == field
    assert toolbox.calls == []


OFFLINE = """
import json, socket, sys, time
def no_dns(*args, **kwargs):
    raise socket.gaierror(-2, "Name or service not known")
socket.getaddrinfo = no_dns  # this process has no network at all
from app.adapters.cmems import fetch_cmems
from app.domain.cmems import CmemsRequest
from app.adapters.cmems_errors import ServiceUnavailable
started = time.monotonic()
try:
    fetch_cmems(CmemsRequest(bbox=(-50, -30, -40, -25), time="2024-03-01T12:00Z"), sys.argv[1], **json.loads(sys.argv[2]))
except ServiceUnavailable as exc:
    print(json.dumps({"code": exc.code, "seconds": time.monotonic() - started}))
"""


@pytest.mark.parametrize(("credentials", "code"), [({"username": "someone", "password": "x"}, "cmems_unreachable"), ({}, "cmems_credentials_missing")])
def test_real_toolbox_offline_answers_within_10_s(credentials: dict[str, str], code: str, tmp_path: Path) -> None:
    """The real toolbox in a fresh process (its retry settings are read at import), stdin open."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("COPERNICUSMARINE_HTTPS", "HTTP_PROXY", "HTTPS_PROXY"))}
    started = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-c", OFFLINE, str(tmp_path), json.dumps(credentials)],
        cwd=REPO, env=env, stdin=subprocess.PIPE, capture_output=True, text=True, timeout=60,
    )
    assert time.monotonic() - started < 30, "the process itself (imports included) took too long"
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["code"] == code
    assert result["seconds"] < 10
