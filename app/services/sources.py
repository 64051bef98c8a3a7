"""Field sources: how a field spec becomes a flow field. One entry per ``source`` name.

A source validates a request into a canonical spec (what identifies the field: identical
specs are the same field) plus, for gridded sources, a data blob (NetCDF bytes), and later
loads the flow field back from the stored spec and blob. Every source implements ``load``
(what Ray tasks need); sources described by JSON alone (``lamb``) also implement ``prepare``.
The gridded ones (``netcdf`` uploads, ``cmems`` snapshots) need their bytes first, which the
service layer obtains (``app.services.gridded``), so their ``spec`` is computable before the
import or download and a repeated request finds its field without either. No database here:
Ray tasks import this module.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, Protocol, cast, runtime_checkable

from app.domain.cmems import CmemsRequest, time_tolerance
from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FlowField
from app.domain.fields.lamb import LambField, Vortex
from app.domain.fields.netcdf import ImportedField, open_current_file, parse_time
from app.domain.fields.projection import GeoFrame
from app.domain.geo import parse_bbox

DEFAULT_GRID_LONG_SIDE = 60


@dataclass(frozen=True)
class PreparedField:
    """A validated field ready to store: ``spec`` is canonical JSON, ``data`` the blob or None."""

    source: str
    spec: dict[str, Any]
    flow: FlowField
    data: bytes | None = None

    @property
    def spec_hash(self) -> str:
        return spec_hash(self.spec)


class FieldSource(Protocol):
    """Loads a stored field (spec and blob) back into a flow field."""

    name: str

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField: ...


@runtime_checkable
class SpecSource(FieldSource, Protocol):
    """A source whose JSON request alone defines the field (inline fields of jobs use these)."""

    def prepare(self, request: dict[str, Any]) -> PreparedField: ...


def spec_hash(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class LambSource:
    """Analytic Lamb vortices (paper eq. 9): ``bounds`` + ``vortices``, the shared scenario format.

    A vortex may drift (``"drift": [u, v]`` m/s); the spec keeps a drift only when it moves, so
    a field without one is the same field (same spec) as before drift existed.
    """

    name = "lamb"

    def prepare(self, request: dict[str, Any]) -> PreparedField:
        bounds, vortices = request.get("bounds"), request.get("vortices")
        if bounds is None:
            raise InvalidInput("bounds", "required for source 'lamb': {x_min, x_max, y_min, y_max}")
        if vortices is None:
            raise InvalidInput("vortices", "required for source 'lamb': a list of {x, y, delta, gamma}")
        spec = {
            "source": self.name,
            "bounds": {key: float(bounds[key]) for key in ("x_min", "x_max", "y_min", "y_max")},
            "vortices": [_vortex_spec(i, v) for i, v in enumerate(vortices)],
        }
        return PreparedField(self.name, spec, self.load(spec, None))

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField:
        bounds = Bounds(**spec["bounds"])
        vortices = (Vortex(v["x"], v["y"], v["delta"], v["gamma"], *v.get("drift", (0.0, 0.0))) for v in spec["vortices"])
        return cast(FlowField, LambField(bounds, tuple(vortices)))


def _vortex_spec(i: int, vortex: dict[str, Any]) -> dict[str, Any]:
    """A vortex's canonical spec: x, y, delta, gamma, and ``drift`` [u, v] m/s when it is not zero."""
    spec: dict[str, Any] = {key: float(vortex[key]) for key in ("x", "y", "delta", "gamma")}
    drift = vortex.get("drift")
    if drift is not None:
        if not isinstance(drift, list | tuple) or len(drift) != 2 or not all(isinstance(c, int | float) and math.isfinite(c) for c in drift):
            raise InvalidInput(f"vortices[{i}].drift", "must be two finite numbers [u, v] m/s")
        if any(drift):
            spec["drift"] = [float(drift[0]), float(drift[1])]
    return spec


NO_CELL_CAP = sys.maxsize
"""Loading a stored gridded field: its size was checked against the cap when it was created."""


def _depth(value: Any) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) or value < 0:
        raise InvalidInput("depth", "must be a finite depth in metres (positive down)")
    return float(value)


def _import(data: bytes, spec: dict[str, Any], max_cells: int, tolerance: timedelta | None = None) -> ImportedField:
    return open_current_file(data, spec["bbox"], spec["time"], spec["depth"], max_cells, tolerance, spec.get("time_end"))


class NetcdfSource:
    """A user's NetCDF file (``file`` bytes) cut to ``bbox`` at ``time``/``depth``; the bytes are the blob.

    The spec names the file by its sha256, so the same file, box, time and depth are one field.
    """

    name = "netcdf"

    def spec(self, request: dict[str, Any], data: bytes) -> dict[str, Any]:
        """The canonical spec, without importing the file."""
        if "bbox" not in request:
            raise InvalidInput("bbox", "required: [lon_min, lat_min, lon_max, lat_max] (or LON_MIN,LAT_MIN,LON_MAX,LAT_MAX)")
        time = request.get("time_start", request.get("time"))
        spec = {
            "source": self.name,
            "sha256": hashlib.sha256(data).hexdigest(),
            "bbox": parse_bbox(request["bbox"]).to_list(),
            "time": None if time is None else parse_time(time).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "depth": _depth(request.get("depth")),
        }
        if request.get("time_end") is not None:  # a window: every time step in [time, time_end]
            if time is None:
                raise InvalidInput("time_start", "required with time_end")
            spec["time_end"] = parse_time(request["time_end"], "time_end").strftime("%Y-%m-%dT%H:%M:%SZ")
        return spec

    def build(self, spec: dict[str, Any], data: bytes, max_cells: int) -> PreparedField:
        """Import the file (the slow part), refusing grids over ``max_cells`` native nodes."""
        return PreparedField(self.name, spec, cast(FlowField, _import(data, spec, max_cells).field), data)

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField:
        if data is None:
            raise InvalidInput("file", "the field's NetCDF data is missing")
        return cast(FlowField, _import(data, spec, NO_CELL_CAP).field)


class CmemsSource:
    """A Copernicus Marine snapshot, or a window of them (``app.adapters.cmems``): the cached NetCDF is the blob, cut to ``bbox`` on load.

    The spec carries the snapshot's cache key (dataset, version, snapped box, time step, depth,
    variables) and the requested box; ``time`` is the dataset step the request maps to, and a
    window (``time_start`` .. ``time_end``) adds ``time_end``, both snapped outward to the steps.
    """

    name = "cmems"
    KEYS = frozenset({"source", "name", "starts", "dataset_id", "dataset_version", "bbox", "time", "time_start", "time_end", "depth"})

    def request(self, request: dict[str, Any]) -> CmemsRequest:
        """The domain request; raises ``InvalidInput`` naming the key."""
        unknown = sorted(set(request) - self.KEYS)
        if unknown:
            raise InvalidInput(unknown[0], f"unknown key for source 'cmems'; known: {', '.join(sorted(self.KEYS))}")
        if "bbox" not in request:
            raise InvalidInput("bbox", "required for source 'cmems'")
        if "time" in request and "time_start" in request:
            raise InvalidInput("time_start", "give time (one snapshot) or time_start and time_end (a window), not both")
        start = "time_start" if "time_start" in request else "time"
        if start not in request:
            raise InvalidInput("time_start" if "time_end" in request else "time", "required for source 'cmems'")
        extra = {k: request[k] for k in ("dataset_id", "dataset_version") if request.get(k) is not None}
        time = parse_time(request[start], start)
        end = None if request.get("time_end") is None else parse_time(request["time_end"], "time_end")
        return CmemsRequest(bbox=request["bbox"], time=time, time_end=end, depth=_depth(request.get("depth")), **extra)

    def spec(self, request: CmemsRequest) -> dict[str, Any]:
        key = request.key_fields()
        return {
            "source": self.name,
            "snapshot": request.cache_key,
            "dataset_id": key["dataset_id"],
            "dataset_version": key["dataset_version"],
            "bbox": request.bbox.to_list(),
            "time": key["time"],
            "depth": request.depth,
            **({"time_end": key["time_end"]} if "time_end" in key else {}),
        }

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField:
        if data is None:
            raise InvalidInput("snapshot", "the field's CMEMS snapshot data is missing")
        return cast(FlowField, _import(data, spec, NO_CELL_CAP, time_tolerance(spec["dataset_id"])).field)


SOURCES: dict[str, FieldSource] = {}


def register_source(source: FieldSource) -> None:
    SOURCES[source.name] = source


register_source(LambSource())
register_source(NetcdfSource())
register_source(CmemsSource())


def get_source(name: str) -> FieldSource:
    if name not in SOURCES:
        raise InvalidInput("source", f"unknown field source {name!r}; known: {', '.join(SOURCES)}")
    return SOURCES[name]


def spec_source(name: str) -> SpecSource:
    """A source that builds a field from its JSON request alone; gridded ones are created first, then used by id."""
    source = get_source(name)
    if not isinstance(source, SpecSource):
        how = "a JSON body with bbox and time" if name == "cmems" else "a multipart upload with file and bbox"
        raise InvalidInput("source", f"{name!r} fields are created by POST /v1/fields with {how}; then pass their field_id")
    return source


def load_flow(spec: dict[str, Any], data: bytes | None) -> FlowField:
    """The flow field of a stored spec (and blob)."""
    return get_source(spec["source"]).load(spec, data)


def geo_frame(flow: FlowField) -> GeoFrame | None:
    """The lon/lat frame of a geographic field, None for a metric one."""
    geo = getattr(flow, "geo", None)
    return geo if isinstance(geo, GeoFrame) else None


def default_grid_shape(bounds: Bounds) -> tuple[int, int]:
    """(ny, nx) sampling for the viewer: 60 samples along the longer side, proportional along the other."""
    long_side = max(bounds.width, bounds.height)
    nx = max(2, round(DEFAULT_GRID_LONG_SIDE * bounds.width / long_side))
    ny = max(2, round(DEFAULT_GRID_LONG_SIDE * bounds.height / long_side))
    return ny, nx
