"""Time in the viewer, as plain functions: the field's time axis, route times and vessel positions.

The API speaks the field's units (ISO-8601 UTC on geographic fields, seconds on metric ones);
the viewer computes in field seconds (UNIX s on geographic fields, like the service) and turns
them back into the field's units for requests, the slider and the route table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from frontend.formats import format_quantity
from frontend.mapframe import FloatArray


def to_seconds(value: str | float) -> float:
    """An API time (ISO-8601 with Z, or seconds) -> field seconds."""
    if isinstance(value, str):
        text = value.strip()
        stamp = datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
        return (stamp if stamp.tzinfo else stamp.replace(tzinfo=UTC)).timestamp()
    return float(value)


def to_api(seconds: float, geographic: bool) -> str | float:
    """Field seconds -> what the API takes as ``departure`` or ``time``: ISO-8601 UTC, or seconds."""
    if geographic:
        return datetime.fromtimestamp(round(seconds), tz=UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    return round(float(seconds), 6)


def time_text(seconds: float, geographic: bool) -> str:
    """A time as the route table and the panel show it: ``2016-09-14 12:00`` UTC, or ``95 s`` / ``2.5 h``."""
    if geographic:
        return datetime.fromtimestamp(round(seconds), tz=UTC).strftime("%Y-%m-%d %H:%M")
    return format_quantity(seconds, "s")


ANALYTIC_CROSSINGS = 2.0
REFERENCE_SPEED = 1.0
"""An analytic field that changes in time has no data span: its slider runs ``ANALYTIC_CROSSINGS`` crossings of the
workspace's longer side at ``REFERENCE_SPEED`` m/s (the API's default vessel speed) from its reference time, long
enough for routes leaving across it to meet different flows (the drifting-vortices scenario: 240 s, its vortices
drift 24-38 m, two to four core radii)."""


def analytic_span(bounds: Mapping[str, float]) -> float:
    """The slider's span (s) on an analytic field that changes in time: see ``ANALYTIC_CROSSINGS``."""
    side = max(float(bounds["x_max"]) - float(bounds["x_min"]), float(bounds["y_max"]) - float(bounds["y_min"]))
    return ANALYTIC_CROSSINGS * side / REFERENCE_SPEED


@dataclass(frozen=True)
class TimeAxis:
    """The slider's axis: field seconds ``first``..``last``, shown in ``unit`` (h or s) from ``first``.

    ``snapshots`` are the field's own times (the slider's marks); ``last`` may run past the
    last snapshot so vessels can be followed to their arrival (the flow holds the last snapshot).
    On an analytic field that changes in time (``analytic``) the flow holds at every time: the
    axis runs ``analytic_span`` from the field's reference time (or on to the latest arrival), and no data ends.
    """

    first: float
    last: float
    snapshots: tuple[float, ...]
    geographic: bool
    window_end: float | None = None
    """Analytic fields: where departure searches end (``first`` plus ``analytic_span``); None on data."""

    @classmethod
    def of_field(
        cls, field: Mapping[str, Any], geographic: bool, until: float | None = None, *, changes_in_time: bool = False
    ) -> TimeAxis | None:
        """The field's axis, or None for a field that does not change in time (nothing to scrub: the slider is hidden).

        A field with several times spans its data; one with one time spans ``analytic_span`` when it
        ``changes_in_time`` (an analytic field: the API lists only its reference time)."""
        times = sorted(to_seconds(t) for t in field.get("times") or [])
        if len(times) >= 2:
            last = times[-1] if until is None else max(times[-1], until)
            return cls(times[0], last, tuple(times), geographic)
        if not changes_in_time:
            return None
        first = times[0] if times else 0.0
        end = first + analytic_span(field["bounds"])
        return cls(first, end if until is None else max(end, until), (first,), geographic, window_end=end)

    @property
    def analytic(self) -> bool:
        return self.window_end is not None

    @property
    def data_end(self) -> float | None:
        """The last time the flow is data (after it the last snapshot holds); None on analytic fields."""
        return None if self.analytic else self.snapshots[-1]

    @property
    def window(self) -> tuple[float, float]:
        """The departures a search spans (field s): the data's times, or ``analytic_span`` on an analytic field."""
        if self.window_end is not None:
            return self.first, self.window_end
        return self.snapshots[0], self.snapshots[-1]

    @property
    def unit(self) -> str:
        """Hours on geographic fields and on metric spans over two hours, else seconds."""
        return "h" if self.geographic or self.last - self.first > 7200 else "s"

    @property
    def scale(self) -> float:
        return 3600.0 if self.unit == "h" else 1.0

    @property
    def span(self) -> float:
        """Slider units from the first time to the last."""
        return (self.last - self.first) / self.scale

    @property
    def step(self) -> float:
        """A round step giving about 50-120 positions over the span (1, 2 or 5 times a power of ten)."""
        raw = self.span / 120
        power = 10.0 ** math.floor(math.log10(raw))
        return next(m * power for m in (1, 2, 5, 10) if m * power >= raw)

    @property
    def slider_max(self) -> float:
        """The span rounded up to a whole step, so the slider's end is a value its steps reach."""
        return round(math.ceil(self.span / self.step - 1e-9) * self.step, 6)

    def to_slider(self, seconds: float) -> float:
        return (seconds - self.first) / self.scale

    def from_slider(self, value: float) -> float:
        return self.first + float(value) * self.scale

    def marks(self) -> tuple[tuple[float, str], ...]:
        """The snapshots, labelled (``09-15 12h`` on geographic fields, ``+40 s`` on metric ones); on analytic
        fields the reference time and the departure window's end."""
        out = []
        for t in self.snapshots + ((self.window_end,) if self.window_end is not None else ()):
            text = datetime.fromtimestamp(round(t), tz=UTC).strftime("%m-%d %Hh") if self.geographic else f"{self.to_slider(t):g}"
            out.append((round(self.to_slider(t), 6), text))
        return tuple(out)


def point_times(path: Mapping[str, Any]) -> FloatArray:
    """Field seconds at each of a route's points: its departure plus the answer's ``point_time``, the
    service's own clock (a leg takes its ground length over the speed, a blocked step ``dt``)."""
    times: FloatArray = to_seconds(path["departure"]) + np.asarray(path["point_time"], dtype=np.float64)
    return times


def vessel_position(points: Sequence[Sequence[float]], times: FloatArray, t: float) -> tuple[float, float]:
    """Where the vessel is at ``t`` (m): on its route, linear between points; at the start before it leaves,
    at the end after it arrives."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return float(np.interp(t, times, p[:, 0])), float(np.interp(t, times, p[:, 1]))
