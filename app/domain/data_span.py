"""The times an answer may stand on: a field's data span, and the refusal of departures outside it.

A gridded field with several snapshots holds data from its first time to its last; before or after
that the flow is only the nearest snapshot held, so a departure there plans on a frozen field
and says nothing true (issue 17 section 4). An analytic field (Lamb vortices) holds at every
time, but its clock is a float of seconds: far from 0 a second's step is lost in rounding (a
departure of 1e17 s gave a route of time 0), so departures are bounded to +-100 years there,
and on a single-snapshot (static) gridded field too.
"""

from __future__ import annotations

import math

from app.domain.errors import InvalidInput
from app.domain.fields.base import FlowField, is_geographic_flow
from app.domain.navigation.paths import format_time

ANALYTIC_SPAN_S = 100 * 365.25 * 86400.0
"""s either side of 0 (or of a static field's only time) a departure may lie: +-100 years."""


def has_time_axis(flow: FlowField) -> bool:
    """Whether ``flow`` is data with several snapshot times (its span is the data's)."""
    times = flow.times
    return math.isfinite(flow.end_time) and times is not None and len(times) > 1


def data_span(flow: FlowField) -> tuple[float, float]:
    """[first, last] s a departure may lie in: the data's times, or +-100 years on analytic and static fields."""
    times = flow.times
    if has_time_axis(flow):
        assert times is not None
        return float(times[0]), float(times[-1])
    centre = 0.0 if times is None or len(times) == 0 else float(times[0])
    return centre - ANALYTIC_SPAN_S, centre + ANALYTIC_SPAN_S


def span_text(flow: FlowField) -> str:
    """The span as people read it: ISO times on geographic fields, seconds on metric ones."""
    lo, hi = data_span(flow)
    geographic = is_geographic_flow(flow)
    if has_time_axis(flow):
        return f"the data's span {format_time(lo, geographic)} to {format_time(hi, geographic)}"
    return f"the span {lo:.6g} to {hi:.6g} s (+-100 years: the field has no time axis to bound it)"


def check_in_data(t: float, flow: FlowField, field: str = "departure") -> float:
    """``t`` s when it lies in ``data_span(flow)``; otherwise an ``InvalidInput`` naming ``field`` and the span."""
    lo, hi = data_span(flow)
    if not math.isfinite(t):
        raise InvalidInput(field, "must be a finite time")
    if not lo <= t <= hi:
        where = "before" if t < lo else "after"
        raise InvalidInput(field, f"{_shown(t, flow)} is {where} {span_text(flow)}")
    return float(t)


def _shown(t: float, flow: FlowField) -> str:
    """``t`` as the user gave it where a date can hold it, else in seconds (a year past 9999 has no ISO form)."""
    try:
        return str(format_time(t, True)) if is_geographic_flow(flow) else f"{t:.6g} s"
    except (ValueError, OverflowError, OSError):
        return f"{t:.6g} s"


def data_span_public(flow: FlowField) -> dict[str, str | float]:
    """``data_start`` / ``data_end`` of a route answer on a gridded field with several times; empty otherwise."""
    if not has_time_axis(flow):
        return {}
    lo, hi = data_span(flow)
    geographic = is_geographic_flow(flow)
    return {"data_start": format_time(lo, geographic), "data_end": format_time(hi, geographic)}


def check_window_in_data(
    window: tuple[float, float] | None, flow: FlowField, field: str = "departure_window"
) -> tuple[float, float] | None:
    """A departure window [start, end] s, start <= end, both ends in ``data_span(flow)`` (errors name ``field``)."""
    if window is None:
        return None
    lo, hi = (check_in_data(float(t), flow, field) for t in window)
    if hi < lo:
        raise InvalidInput(field, "must be [start, end] with start <= end")
    return lo, hi
