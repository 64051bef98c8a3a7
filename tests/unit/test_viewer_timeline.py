"""The viewer's time helpers against the service's own geometry (no browser, no server)."""

from __future__ import annotations

from frontend import timeline as tl


def test_the_vessel_follows_the_answers_clock_and_waits_at_its_ends() -> None:
    path = {
        "points": [[0.0, 0.0], [10.0, 0.0], [10.0, 0.0], [10.0, 30.0]],
        "point_time": [0.0, 10.0, 20.0, 30.0],
        "departure": 100.0,
        "time": 30.0,
    }  # a blocked step in the middle
    times = tl.point_times(path)
    assert times.tolist() == [100.0, 110.0, 120.0, 130.0]
    assert tl.vessel_position(path["points"], times, 50.0) == (0.0, 0.0)  # before it leaves: at its start
    assert tl.vessel_position(path["points"], times, 105.0) == (5.0, 0.0)
    assert tl.vessel_position(path["points"], times, 125.0) == (10.0, 15.0)
    assert tl.vessel_position(path["points"], times, 1e9) == (10.0, 30.0)  # after it arrives: at its end
