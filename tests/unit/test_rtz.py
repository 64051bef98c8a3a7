"""RTZ 1.2 export: parsed back (namespace, unique waypoint ids, a calculated schedule with rising ETAs), the
stated effort error checked against an independent integration of the waypoints' legs."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from datetime import datetime

import numpy as np
import pyproj
import pytest

from app.domain.algorithms.planner import Planner
from app.domain.errors import InvalidInput
from app.domain.export import FLOWROUTE_NS, RTZ_NS, render_routes
from app.domain.fields.gridded import GriddedField
from app.domain.fields.projection import GeoFrame
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World
from app.domain.routes import Route, build_routes

NS = {"r": RTZ_NS, "f": FLOWROUTE_NS}
FRAME = GeoFrame(-44.0, -24.0)
CURRENT = (0.3, 0.0)
"""A uniform eastward current (m/s): a leg's effort is |ground velocity - current|^2 x its duration."""
ISLAND = np.array([[-8e3, -12e3], [8e3, -12e3], [8e3, 12e3], [-8e3, 12e3]])


def routes(starts: list[list[float]]) -> list[Route]:
    x = np.linspace(-40e3, 40e3, 17)
    y = np.linspace(-30e3, 30e3, 13)
    u = np.full((y.size, x.size), CURRENT[0])
    flow = GriddedField(x, y, u, np.zeros_like(u), geo=FRAME, times=np.array([1_709_287_200.0]))
    world = World(flow, (30e3, 0.0), Vessel(step_length=3e3), (ISLAND,))
    return build_routes(Planner(world).routes(np.array(starts, dtype=np.float64)), world, planned=True)


def crosses(a: np.ndarray, b: np.ndarray, polygon: np.ndarray) -> bool:
    """Whether segment ab properly crosses an edge of ``polygon`` (orientation tests)."""

    def side(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> float:
        return float(np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])))

    edges = zip(polygon, np.roll(polygon, -1, axis=0), strict=True)
    return any(side(a, b, c) * side(a, b, d) < 0 and side(c, d, a) * side(c, d, b) < 0 for c, d in edges)


def test_rtz_round_trip_with_thinned_waypoints_and_a_stated_effort_bound() -> None:
    (route,) = routes([[-30e3, 2e3]])  # around the island: the route turns, then runs straight
    root = ET.fromstring(render_routes([route], "rtz", "planner")[0])
    assert root.tag == f"{{{RTZ_NS}}}route" and root.get("version") == "1.2"
    waypoints = root.findall("r:waypoints/r:waypoint", NS)
    ids = [w.get("id") for w in waypoints]
    assert len(set(ids)) == len(ids) == len(waypoints) and 2 <= len(ids) < len(route.points) / 2
    lonlat = np.array([[float(w.find("r:position", NS).get(k, "nan")) for k in ("lon", "lat")] for w in waypoints])  # type: ignore[union-attr]
    np.testing.assert_allclose(lonlat[[0, -1]], route.lonlat[[0, -1]], atol=1e-7)  # type: ignore[index]
    elements = root.findall("r:schedules/r:schedule/r:calculated/r:scheduleElement", NS)
    assert [e.get("waypointId") for e in elements] == ids
    times = [datetime.fromisoformat(e.get("etd") or e.get("eta") or "") for e in elements]
    assert elements[0].get("etd") is not None and all(e.get("eta") is not None for e in elements[1:])
    assert all(b > a for a, b in itertools.pairwise(times))
    assert times[0].timestamp() == pytest.approx(route.path.departure)
    assert times[-1].timestamp() == pytest.approx(route.path.arrival, abs=1e-3)

    # Independently: sail the waypoints' rhumb lines (WGS 84 Mercator of the frame's centre, by PROJ) at the
    # speeds the ETAs imply; no leg may cross the island, and the file's stated effort must be what that costs.
    merc = pyproj.Proj(f"+proj=merc +lat_ts={FRAME.lat0} +lon_0={FRAME.lon0} +ellps=WGS84")
    x, y = merc(lonlat[:, 0], lonlat[:, 1])
    ox, oy = merc(FRAME.lon0, FRAME.lat0)
    xy = np.column_stack([np.asarray(x) - ox, np.asarray(y) - oy])
    assert not any(crosses(a, b, ISLAND) for a, b in itertools.pairwise(xy))
    geod = pyproj.Geod(ellps="WGS84")
    effort = 0.0
    for (a, b), (ta, tb) in zip(itertools.pairwise(lonlat), itertools.pairwise(times), strict=True):
        azimuth, _, metres = geod.inv(a[0], a[1], b[0], b[1])
        seconds = (tb - ta).total_seconds()
        ground = metres / seconds * np.array([np.sin(np.deg2rad(azimuth)), np.cos(np.deg2rad(azimuth))])
        effort += float(np.sum((ground - CURRENT) ** 2)) * seconds
    stated = root.find("r:extensions/r:extension/f:effort", NS)
    assert stated is not None
    full, thinned, error, bound = (float(stated.get(k, "nan")) for k in ("route", "waypoints", "relativeError", "bound"))
    assert full == pytest.approx(route.path.effort, rel=1e-6) and bound == 0.005
    assert thinned == pytest.approx(effort, rel=2e-3)  # the ETAs are rounded to the millisecond
    assert error == pytest.approx(abs(thinned - full) / full, rel=1e-3) and error <= bound


def test_rtz_needs_one_geographic_route() -> None:
    with pytest.raises(InvalidInput, match="one route") as exc:
        render_routes(routes([[-30e3, 20e3], [-30e3, -20e3]]), "rtz")
    assert exc.value.field == "format"
