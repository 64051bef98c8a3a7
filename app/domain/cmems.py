"""CMEMS requests: which snapshot (or window of them) of which dataset, region and depth, and its cache key.

Pure arithmetic on the dataset's time step and the 1/12 degree grid, so that every layer can validate and
key a request without the network. Fetching it (the toolbox, credentials, deadlines, the on-disk cache and
its locks) is the adapter's work: ``app.adapters.cmems``.

The cache is keyed by dataset, version, the box snapped outward to the 1/12 degree grid, the time rounded
to the dataset's step, the depth and the variables. A request with ``time_end`` is a window: both ends are
snapped outward to the dataset's steps (so the flow is interpolated, not held, up to the window's ends),
and the key carries the snapped window; the data must reach each end of the window within one step.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any

from app.domain.errors import InvalidInput
from app.domain.fields.netcdf import parse_time
from app.domain.geo import BBox, parse_bbox

DEFAULT_DATASET = "cmems_mod_glo_phy_anfc_0.083deg_PT1H-m"
"""Global physics analysis/forecast, hourly mean surface fields, 1/12 deg (the paper's Exp 5)."""
GRID_STEP = 1.0 / 12.0
"""The GLO12 grid: longitudes -180 + k/12, latitudes -80 + k/12 (degrees)."""
GRID_ORIGIN = (-180.0, -80.0)
SURFACE_DEPTH = 0.49402499198913574
"""The first GLO12 level (m); asking min = max = this selects the surface."""
CACHE_SCHEMA = 1
"""Bump when the cached file layout changes, so old files are not served as hits."""
_ID_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]*$")


def _dataset_step(dataset_id: str) -> tuple[str, int]:
    """The time step the id declares: ('hour', n) for PTnH, ('day', n) for PnD, ('month', n) for PnM."""
    if match := re.search(r"_PT(\d+)H(?:-|$)", dataset_id):
        return "hour", int(match.group(1))
    if match := re.search(r"_P(\d+)D(?:-|$)", dataset_id):
        return "day", int(match.group(1))
    if match := re.search(r"_P(\d+)M(?:-|$)", dataset_id):
        return "month", int(match.group(1))
    return "hour", 1


def _round_time(dataset_id: str, t: datetime, how: str = "nearest") -> datetime:
    """The step boundary of the dataset ``nearest`` to ``t`` (a snapshot is fetched and keyed
    there), or the one at or before it (``floor``) or at or after it (``ceil``): a window's ends."""
    unit, n = _dataset_step(dataset_id)
    if unit == "month":
        first = datetime(t.year, t.month, 1)
        if how == "ceil" and t > first:
            return datetime(t.year + t.month // 12, t.month % 12 + 1, 1)
        return first
    seconds = 3600 * n if unit == "hour" else 86400 * n
    epoch = datetime(1970, 1, 1)
    steps = (t - epoch).total_seconds() / seconds
    k = math.floor(steps) if how == "floor" else math.ceil(steps) if how == "ceil" else round(steps)
    return epoch + timedelta(seconds=k * seconds)


def _steps_between(dataset_id: str, start: datetime, end: datetime) -> int:
    """Dataset steps from ``start`` to ``end`` (both on the step grid), ends included."""
    unit, n = _dataset_step(dataset_id)
    if unit == "month":
        return ((end.year - start.year) * 12 + end.month - start.month) // n + 1
    seconds = 3600 * n if unit == "hour" else 86400 * n
    return round((end - start).total_seconds() / seconds) + 1


def time_tolerance(dataset_id: str) -> timedelta:
    """How far the served step may be from the requested time: one step of the dataset."""
    unit, n = _dataset_step(dataset_id)
    return timedelta(hours=n) if unit == "hour" else timedelta(days=n if unit == "day" else 31 * n)


def _snap(value: float, origin: float, up: bool) -> float:
    k = (value - origin) / GRID_STEP
    k = math.ceil(k - 1e-6) if up else math.floor(k + 1e-6)
    return round(origin + k * GRID_STEP, 6)


@dataclass(frozen=True, kw_only=True)
class CmemsRequest:
    """One CMEMS snapshot (or with ``time_end`` a window of them): region, time, depth (None = surface), dataset and variables."""

    bbox: BBox
    time: datetime
    time_end: datetime | None = None
    dataset_id: str = DEFAULT_DATASET
    dataset_version: str | None = None
    depth: float | None = None
    variables: tuple[str, ...] = ("uo", "vo")

    def __post_init__(self) -> None:
        object.__setattr__(self, "bbox", self.bbox if isinstance(self.bbox, BBox) else parse_bbox(self.bbox))
        object.__setattr__(self, "time", parse_time(self.time))
        if self.time_end is not None:
            object.__setattr__(self, "time_end", parse_time(self.time_end, "time_end"))
            if self.time_end < self.time:
                raise InvalidInput("time_end", f"{self.time_end:%Y-%m-%dT%H:%M:%SZ} is before the window's start {self.time:%Y-%m-%dT%H:%M:%SZ}")
        if not isinstance(self.dataset_id, str) or not _ID_PATTERN.match(self.dataset_id):
            raise InvalidInput("dataset_id", "must be a CMEMS dataset id such as cmems_mod_glo_phy_anfc_0.083deg_PT1H-m")
        if self.dataset_version is not None and not _ID_PATTERN.match(self.dataset_version):
            raise InvalidInput("dataset_version", "must be a version label such as 202406")
        if self.depth is not None and (isinstance(self.depth, bool) or not math.isfinite(self.depth) or self.depth < 0):
            raise InvalidInput("depth", "must be a finite depth in metres (positive down)")
        names = tuple(self.variables)
        if len(names) < 2 or not all(isinstance(v, str) and _ID_PATTERN.match(v) for v in names):
            raise InvalidInput("variables", 'must name the eastward and northward components, e.g. ["uo", "vo"]')
        object.__setattr__(self, "variables", names)

    @property
    def snapped_bbox(self) -> BBox:
        """The box grown outward to the 1/12 degree grid: near-identical boxes share one file."""
        lon0, lat0 = GRID_ORIGIN
        b = self.bbox
        return BBox(
            _snap(b.lon_min, lon0, False), _snap(b.lat_min, lat0, False), _snap(b.lon_max, lon0, True), _snap(b.lat_max, lat0, True)
        )

    @property
    def fetch_time(self) -> datetime:
        """The snapshot's step, or the window's first step (at or before its start)."""
        return _round_time(self.dataset_id, self.time, "nearest" if self.time_end is None else "floor")

    @property
    def fetch_end(self) -> datetime | None:
        """A window's last step (at or after its end); None for a snapshot."""
        return None if self.time_end is None else _round_time(self.dataset_id, self.time_end, "ceil")

    @property
    def estimated_steps(self) -> int:
        """Time steps the request spans: 1 for a snapshot."""
        end = self.fetch_end
        return 1 if end is None else _steps_between(self.dataset_id, self.fetch_time, end)

    def key_fields(self) -> dict[str, Any]:
        return {
            "schema": CACHE_SCHEMA,
            "dataset_id": self.dataset_id,
            "dataset_version": self.dataset_version or "default",
            "bbox": self.snapped_bbox.to_list(),
            "time": self.fetch_time.strftime("%Y-%m-%dT%H:%M:%SZ"),
            "depth": "surface" if self.depth is None else round(float(self.depth), 3),
            "variables": sorted(self.variables),
            # Only windows carry an end, so a snapshot's key (and its cached file) is what it always was.
            **({} if self.fetch_end is None else {"time_end": self.fetch_end.strftime("%Y-%m-%dT%H:%M:%SZ")}),
        }

    @property
    def cache_key(self) -> str:
        """sha256 (first 32 hex digits) of the canonical JSON of ``key_fields``."""
        canonical = json.dumps(self.key_fields(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:32]

    def cache_path(self, cache_dir: Path) -> Path:
        return Path(cache_dir) / "cmems" / self.dataset_id / (self.dataset_version or "default") / f"{self.cache_key}.nc"

    def estimated_nodes(self) -> int:
        b = self.snapped_bbox
        return (round((b.lon_max - b.lon_min) / GRID_STEP) + 1) * (round((b.lat_max - b.lat_min) / GRID_STEP) + 1)


def check_window_covered(request: CmemsRequest, times: tuple[datetime, ...], tolerance: timedelta) -> None:
    """The data must reach each end of the window within one step (the toolbox silently serves what it has)."""
    assert request.time_end is not None
    served = f"the dataset serves {times[0]:%Y-%m-%dT%H:%M:%SZ} .. {times[-1]:%Y-%m-%dT%H:%M:%SZ}"
    if times[0] - request.time > tolerance:
        raise InvalidInput("time_start", f"the window starts before the data: {served}")
    if request.time_end - times[-1] > tolerance:
        raise InvalidInput("time_end", f"the window ends after the data: {served}")
