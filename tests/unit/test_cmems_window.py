"""CMEMS windows: the toolbox is asked for a time range, every snapshot in it is kept, cached once.

The same fake as ``test_cmems_fetch`` (only ``copernicusmarine.open_dataset`` replaced by one
that cuts a local file written in ``subset()``'s structure); everything after it is real.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import xarray as xr

from app.adapters.cmems import fetch_cmems, load_cmems_field
from app.domain.cmems import CmemsRequest
from app.domain.errors import InvalidInput
from app.domain.fields.netcdf import unix_seconds
from tests.unit.currents_files import truth, write_currents
from tests.unit.test_cmems_fetch import FakeToolbox

BOX = (-45.5, -27.5, -44.5, -27.0)
HOURS = tuple(f"2024-03-01T{h:02d}:00" for h in range(8, 14))
"""The store's six hourly steps, 08:00 .. 13:00."""


@pytest.fixture(autouse=True)
def no_credentials(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    for name in ("COPERNICUSMARINE_SERVICE_USERNAME", "COPERNICUSMARINE_SERVICE_PASSWORD"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("COPERNICUSMARINE_CREDENTIALS_DIRECTORY", str(tmp_path / "home" / ".copernicusmarine"))


@pytest.fixture
def toolbox(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> FakeToolbox:
    import copernicusmarine

    store = write_currents(tmp_path / "store.nc", lon_range=(-47.0, -43.0), lat_range=(-29.0, -25.0), times=HOURS)
    fake = FakeToolbox(store)
    monkeypatch.setattr(copernicusmarine, "open_dataset", fake)
    return fake


def request(**overrides: Any) -> CmemsRequest:
    values: dict[str, Any] = {"bbox": BOX, "time": "2024-03-01T09:20:00Z", "time_end": "2024-03-01T11:40:00Z"}
    values.update(overrides)
    return CmemsRequest(**values)


def hour(h: int) -> datetime:
    return datetime(2024, 3, 1, h)


def test_a_window_asks_for_the_range_and_keeps_every_step(toolbox: FakeToolbox, tmp_path: Path) -> None:
    (field, meta), path = load_cmems_field(request(), tmp_path, username="a", password="b")
    (call,) = toolbox.calls
    # Snapped outward to the hourly steps: the flow over 09:20 .. 11:40 is interpolated, never held.
    assert call["start_datetime"] == hour(9).replace(tzinfo=UTC) and call["end_datetime"] == hour(12).replace(tzinfo=UTC)
    assert meta.times == (hour(9), hour(10), hour(11), hour(12)) and meta.time == hour(9)
    np.testing.assert_array_equal(field.time_axis, [unix_seconds(hour(h)) for h in (9, 10, 11, 12)])
    with xr.open_dataset(path) as cached:
        assert cached.sizes["time"] == 4
    # The flow at 10:30 is halfway between the store's steps 2 (10:00) and 3 (11:00).
    point = np.zeros((1, 2))  # the box centre, (-45, -27.25)
    u2, v2 = truth(np.array(-45.0), np.array(-27.25), 0, 2)
    u3, v3 = truth(np.array(-45.0), np.array(-27.25), 0, 3)
    got = field.velocity(point, unix_seconds(datetime(2024, 3, 1, 10, 30)))[0]
    np.testing.assert_allclose(got, [(u2 + u3) / 2, (v2 + v3) / 2], atol=2e-4)
    # The same window, and one that snaps to the same steps, come from the cache.
    again = load_cmems_field(request(time="2024-03-01T09:05Z", time_end="2024-03-01T11:55Z"), tmp_path, username="a", password="b")[1]
    assert again == path and len(toolbox.calls) == 1


def test_the_key_includes_the_window_and_snapshots_keep_theirs() -> None:
    window = request()
    snapshot = CmemsRequest(bbox=BOX, time="2024-03-01T11:10:00Z")
    assert snapshot.cache_key == "d1714d08e314e8b28959e1334a2b6a16"  # as computed before windows existed
    assert "time_end" not in snapshot.key_fields() and snapshot.estimated_steps == 1
    assert window.key_fields()["time"] == "2024-03-01T09:00:00Z" and window.key_fields()["time_end"] == "2024-03-01T12:00:00Z"
    assert window.estimated_steps == 4
    keys = {window.cache_key, request(time_end="2024-03-01T12:40Z").cache_key, request(time="2024-03-01T08:40Z").cache_key}
    keys |= {CmemsRequest(bbox=BOX, time="2024-03-01T09:00Z").cache_key}
    assert len(keys) == 4
    daily = request(dataset_id="cmems_mod_glo_phy-cur_anfc_0.083deg_P1D-m", time="2024-03-01T11:10Z", time_end="2024-03-03T01:00Z")
    assert (daily.fetch_time, daily.fetch_end, daily.estimated_steps) == (datetime(2024, 3, 1), datetime(2024, 3, 4), 4)
    monthly = request(dataset_id="cmems_mod_glo_phy_my_0.083deg_P1M-m", time="2024-11-15T00:00Z", time_end="2024-12-02T00:00Z")
    assert (monthly.fetch_time, monthly.fetch_end, monthly.estimated_steps) == (datetime(2024, 11, 1), datetime(2025, 1, 1), 3)


def test_a_window_the_data_does_not_cover_is_refused_and_not_cached(toolbox: FakeToolbox, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    for bad, field in (({"time_end": "2024-03-01T18:00Z"}, "time_end"), ({"time": "2024-03-01T02:00Z"}, "time_start")):
        with pytest.raises(InvalidInput) as err:
            fetch_cmems(request(**bad), cache, username="a", password="b")
        assert err.value.field == field and "serves 2024-03-01T" in err.value.reason
    assert not list(cache.rglob("*.nc"))
    # Within one step of the data's ends is fine (like a snapshot's time).
    fetch_cmems(request(time="2024-03-01T07:30Z", time_end="2024-03-01T13:30Z"), cache, username="a", password="b")


def test_bad_windows_fail_before_any_call(toolbox: FakeToolbox, tmp_path: Path) -> None:
    with pytest.raises(InvalidInput) as err:
        request(time_end="2024-03-01T08:00Z")
    assert err.value.field == "time_end" and "before" in err.value.reason
    with pytest.raises(InvalidInput) as err:
        request(time_end="tomorrow")
    assert err.value.field == "time_end"
    # 91 nodes x 4 steps is over 16 x 20 values.
    with pytest.raises(InvalidInput) as err:
        fetch_cmems(request(), tmp_path, username="a", password="b", max_cells=20)
    assert err.value.field == "bbox"
    with pytest.raises(InvalidInput) as err:
        fetch_cmems(request(time_end="2024-03-05T00:00Z"), tmp_path, username="a", password="b", max_cells=100)
    assert err.value.field == "time_end" and "time steps" in err.value.reason
    assert toolbox.calls == []


def test_cli_fetch_takes_a_window(toolbox: FakeToolbox, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import main

    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_USERNAME", "a")
    monkeypatch.setenv("COPERNICUSMARINE_SERVICE_PASSWORD", "b")
    args = ["field", "fetch", "--bbox=-45.5,-27.5,-44.5,-27.0", "--time", "2024-03-01T09:20Z", "--time-end", "2024-03-01T11:40Z"]
    assert main([*args, "--cache-dir", str(tmp_path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["times"] == ["2024-03-01T09:00:00Z", "2024-03-01T10:00:00Z", "2024-03-01T11:00:00Z", "2024-03-01T12:00:00Z"]
    assert out["cache_key"] == request().cache_key and Path(out["path"]).is_file()
    assert main([*args[:-2], "--time-end", "2024-03-01T08:00Z", "--cache-dir", str(tmp_path)]) == 2
    assert "time_end" in capsys.readouterr().err
