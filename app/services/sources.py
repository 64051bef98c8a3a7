"""Field sources: how a field spec becomes a flow field. One entry per ``source`` name.

A source validates a request into a canonical spec (what identifies the field: identical
specs are the same field) plus, for gridded sources, a data blob (NetCDF or ``.npz`` bytes),
and later loads the flow field back from the stored spec and blob. To add one (CMEMS, NetCDF
upload), implement ``FieldSource`` and call ``register_source``. No database here: Ray tasks
import this module.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Protocol, cast

from app.domain.errors import InvalidInput
from app.domain.fields.base import Bounds, FlowField
from app.domain.fields.lamb import LambField, Vortex
from app.domain.fields.projection import GeoFrame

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
    """Turns a request (``FieldCreate`` as a dict) into a ``PreparedField`` and a stored one back into a field."""

    name: str

    def prepare(self, request: dict[str, Any]) -> PreparedField: ...

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField: ...


def spec_hash(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


class LambSource:
    """Analytic Lamb vortices (paper eq. 9): ``bounds`` + ``vortices``, the shared scenario format."""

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
            "vortices": [{key: float(v[key]) for key in ("x", "y", "delta", "gamma")} for v in vortices],
        }
        return PreparedField(self.name, spec, self.load(spec, None))

    def load(self, spec: dict[str, Any], data: bytes | None) -> FlowField:
        bounds = Bounds(**spec["bounds"])
        return cast(FlowField, LambField(bounds, tuple(Vortex(**v) for v in spec["vortices"])))


SOURCES: dict[str, FieldSource] = {}


def register_source(source: FieldSource) -> None:
    SOURCES[source.name] = source


register_source(LambSource())


def get_source(name: str) -> FieldSource:
    if name not in SOURCES:
        raise InvalidInput("source", f"unknown field source {name!r}; known: {', '.join(SOURCES)}")
    return SOURCES[name]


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
