"""The panel's HTML: the route table, the route legend and the flow-speed colour bar.

Small type and tight cells so the route table's ten columns fit the docked panel of a 1600 px window.
"""

from __future__ import annotations

import html
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from frontend.charts import nice_ticks
from frontend.colors import COLORMAP, colormap_rgb
from frontend.formats import EFFORT_UNIT, format_effort, format_quantity


def colorbar_html(vmax: float, units: str = "m/s", name: str = COLORMAP) -> str:
    """A horizontal colour bar (CSS gradient sampled from the colour map) with tick labels."""
    stops = ", ".join(f"rgb({r},{g},{b}) {100 * i / 10:.0f}%" for i, (r, g, b) in enumerate(colormap_rgb(np.linspace(0, 1, 11), name)))
    ticks = "".join(
        f'<span style="position:absolute;left:{100 * t / vmax:.1f}%;transform:translateX(-50%)">{t:g}</span>'
        for t in nice_ticks(0.0, vmax, 5)
    )
    return (
        '<div style="padding:0 0.75em 1.6em 0.75em;font-size:0.8em">'
        f"<div>flow speed ({html.escape(units)})</div>"
        f'<div style="height:12px;border-radius:2px;background:linear-gradient(to right, {stops})"></div>'
        f'<div style="position:relative">{ticks}</div></div>'
    )


@dataclass(frozen=True)
class RouteRow:
    """One line of the route table."""

    label: str
    start: str
    """As the user reads it: lon/lat on geographic fields, else metres (``format_point``)."""
    departure: str
    arrival: str
    """In the field's units: UTC date and time on geographic fields, else seconds (``timeline.time_text``)."""
    effort: float
    time: float
    distance: float
    steps: int
    reached: bool
    effort_ratio: float | None


ROUTE_COLUMNS = (
    ("route", "algorithm·reward and seed of the job, or the planner's reference route"),
    ("start", "where the route starts: lon, lat on geographic fields, else m"),
    ("dep.", "departure: UTC month-day hour:minute on geographic fields (the year in the cell's tooltip), else s"),
    ("arr.", "arrival (departure + travel time): UTC month-day hour:minute on geographic fields, else s"),
    (f"effort ({EFFORT_UNIT})", "the time integral of the squared through-water speed (SPEC 1, kappa = 1, beta = 2)"),
    ("time", "travel time (s, min, h or d)"),
    ("dist.", "distance sailed (m or km), blocked steps excluded"),
    ("steps", "vessel steps (learned routes) or lattice legs (planner)"),
    ("reached", "whether the route came within the goal radius"),
    ("effort ratio", "effort / the planner's effort from the same start; – if it did not arrive"),
)
"""The route table's headers, short so all ten columns fit the docked panel, each with a tooltip."""


def _time_cell(text: str, style: str) -> str:
    """A departure or arrival cell: a UTC ``2024-03-01 00:00`` as ``03-01 00:00`` on two lines if need be (the year
    and the zone in its tooltip), seconds (``2.5 min``) as they are."""
    if len(text) == 16 and text[4] == "-" and text[10] == " ":
        day, clock = text[5:10], text[11:]
        nowrap = '<span style="white-space:nowrap">'
        return f'<td title="{html.escape(text)} UTC" style="{style}">{nowrap}{day}</span> {nowrap}{clock}</span></td>'
    return f'<td style="{style}">{html.escape(text)}</td>'


def route_table_html(rows: Sequence[RouteRow], start_label: str = "start") -> str:
    """The route table, small type and tight cells so all ten columns fit the docked panel in a 1600 px
    window even with lon/lat starts, dates and 6-digit efforts (markdown tables kept the panel's large type):
    labels, starts and times may wrap at their spaces, headers are short with their meaning in tooltips."""
    if not rows:
        return '<p style="padding:0 0.75em;font-size:0.85em"><i>No routes yet: click on the map to ask for one.</i></p>'
    wrap = "padding:1px 2px;text-align:right"
    cell = wrap + ";white-space:nowrap"
    head = [(start_label if name == "start" else name, tip) for name, tip in ROUTE_COLUMNS]
    out = [
        '<table style="font-size:0.66em;border-collapse:collapse;margin:0 0.25em;line-height:1.25">',
        "<tr>"
        + "".join(f'<th title="{html.escape(tip)}" style="padding:1px 2px;vertical-align:bottom">{html.escape(h)}</th>' for h, tip in head)
        + "</tr>",
    ]
    for r in rows:
        ratio = "–" if r.effort_ratio is None or not math.isfinite(r.effort_ratio) else f"{r.effort_ratio:.3f}"
        rest = [
            format_effort(r.effort),
            format_quantity(r.time, "s"),
            format_quantity(r.distance, "m"),
            str(r.steps),
            "yes" if r.reached else "no",
            ratio,
        ]
        out.append(
            "<tr>"
            + "".join(f'<td style="{wrap}">{html.escape(v)}</td>' for v in (r.label, r.start))
            + _time_cell(r.departure, wrap)
            + _time_cell(r.arrival, wrap)
            + "".join(f'<td style="{cell}">{html.escape(v)}</td>' for v in rest)
            + "</tr>"
        )
    return "".join(out) + "</table>"


def legend_html(entries: Sequence[tuple[str, tuple[int, int, int]]]) -> str:
    """Colour swatches with labels, one line per route colour."""
    lines = "".join(
        f'<div><span style="display:inline-block;width:1.6em;height:0.35em;margin-right:0.5em;vertical-align:middle;'
        f'background:rgb({r},{g},{b});border:1px solid #555"></span>{html.escape(label)}</div>'
        for label, (r, g, b) in entries
    )
    return f'<div style="padding:0 0.75em;font-size:0.85em">{lines}</div>'
