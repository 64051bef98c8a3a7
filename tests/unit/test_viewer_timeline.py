"""The viewer's time helpers against the service's own geometry (no browser, no server)."""

from __future__ import annotations

import numpy as np
import pytest

from app.domain.fields.projection import GeoFrame
from frontend import timeline as tl


def test_a_planner_route_shares_its_time_by_ground_length_on_the_sphere() -> None:
    # Southward along 30°W from 10°S to 40°S: the Mercator frame stretches the southern legs by up to 1.3 x.
    frame = GeoFrame(lon0=-30.0, lat0=-25.0)
    lonlat = np.column_stack([np.full(61, -30.0), np.linspace(-10.0, -40.0, 61)])
    points = frame.to_xy(lonlat)
    path = {"points": points.tolist(), "lonlat": lonlat.tolist(), "departure": "2024-03-01T00:00:00Z", "time": 86400.0}
    ground = frame.ground_length(points[:-1], points[1:])
    want = tl.to_seconds("2024-03-01T00:00:00Z") + 86400.0 * np.concatenate([[0.0], np.cumsum(ground)]) / ground.sum()
    times = tl.point_times(path, uniform=False)
    assert times == pytest.approx(want, abs=1.0)  # within a second of a day's voyage
    frame_share = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(points, axis=0).T))])
    assert (
        np.abs(tl.to_seconds(path["departure"]) + 86400.0 * frame_share / frame_share[-1] - want).max() > 1800
    )  # frame metres: off by over half an hour


def test_a_learned_route_takes_one_dt_a_step_and_the_vessel_waits_at_its_ends() -> None:
    path = {
        "points": [[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 30.0]],
        "departure": 100.0,
        "time": 30.0,
    }  # a blocked step in the middle
    times = tl.point_times(path, uniform=True)
    assert times.tolist() == [100.0, 110.0, 120.0, 130.0]
    assert tl.vessel_position(path["points"], times, 50.0) == (0.0, 0.0)  # before it leaves: at its start
    assert tl.vessel_position(path["points"], times, 105.0) == (5.0, 0.0)
    assert tl.vessel_position(path["points"], times, 125.0) == (10.0, 15.0)
    assert tl.vessel_position(path["points"], times, 1e9) == (10.0, 30.0)  # after it arrives: at its end
