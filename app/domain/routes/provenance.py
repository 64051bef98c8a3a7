"""What an answer stands on, stated with it: the field (its id and source), the data's time span,
the request's hash and FlowRoute's version. Every route answer and export carries this object,
so a route found in a file months later can be traced to the data and the question behind it.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from app import __version__
from app.domain.data_span import has_time_axis
from app.domain.fields.base import FlowField, is_geographic_flow
from app.domain.fields.lamb import LambField
from app.domain.navigation.paths import format_time


def request_sha256(request: Any) -> str:
    """sha256 of the request as canonical JSON (sorted keys, no spaces): the same question hashes the same."""
    text = json.dumps(request, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def file_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def analytic_source(flow: LambField) -> dict[str, Any]:
    """An analytic field's source: its parameters (SPEC 1's Lamb vortices and the workspace)."""
    return {
        "source": "lamb",
        "bounds": flow.bounds.to_dict(),
        "vortices": [
            {
                "x": v.x,
                "y": v.y,
                "delta": v.delta,
                "gamma": v.gamma,
                **({"drift": [v.drift_u, v.drift_v]} if v.drift_u or v.drift_v else {}),
            }
            for v in flow.vortices
        ],
    }


def data_time_span(flow: FlowField) -> dict[str, Any] | None:
    """The times the field's data covers (first and last snapshot), None for an analytic field."""
    times = flow.times
    if isinstance(flow, LambField) or times is None or len(times) == 0:
        return None
    geographic = is_geographic_flow(flow)
    first, last = float(times[0]), float(times[-1])
    return {
        "start": format_time(first, geographic),
        "end": format_time(last, geographic),
        "snapshots": len(times) if has_time_axis(flow) else 1,
    }


def provenance(field_id: str, source: dict[str, Any], flow: FlowField, request: Any) -> dict[str, Any]:
    """The ``provenance`` object of an answer about routes on ``flow`` for ``request``."""
    return {
        "field_id": field_id,
        "source": source,
        "data_span": data_time_span(flow),
        "request_sha256": request_sha256(request),
        "flowroute_version": __version__,
    }
