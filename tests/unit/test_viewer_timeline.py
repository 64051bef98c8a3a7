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


def test_an_analytic_field_that_changes_in_time_gets_a_window_from_its_reference_time() -> None:
    field = {"times": [0.0], "bounds": {"x_min": 0, "x_max": 120, "y_min": 0, "y_max": 100}}
    assert tl.TimeAxis.of_field(field, geographic=False) is None  # static: no slider
    axis = tl.TimeAxis.of_field(field, geographic=False, changes_in_time=True)
    assert axis is not None and axis.analytic and axis.data_end is None
    # Two crossings of the longer side (120 m) at 1 m/s, in seconds from t = 0.
    assert (axis.first, axis.last, axis.window, axis.unit) == (0.0, 240.0, (0.0, 240.0), "s")
    assert axis.marks() == ((0.0, "0"), (240.0, "240"))
    # Routes arriving later stretch the slider, not the departure window.
    later = tl.TimeAxis.of_field(field, geographic=False, until=300.0, changes_in_time=True)
    assert later is not None and later.last == 300.0 and later.window == (0.0, 240.0)
    # Data with several times keep their own span and end.
    data = tl.TimeAxis.of_field({"times": [10.0, 20.0, 30.0], "bounds": field["bounds"]}, geographic=False, until=50.0)
    assert data is not None and not data.analytic and data.window == (10.0, 30.0) and data.data_end == 30.0 and data.last == 50.0
