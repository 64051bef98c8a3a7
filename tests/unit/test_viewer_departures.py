"""The viewer's departure chart (frontend/departures.py, charts.BarChart): the best marked, no bar where no route
arrives, and a point of the chart read back as its bar."""

from __future__ import annotations

import math

import numpy as np

from frontend.charts import BarChart
from frontend.departures import BEST_RGB, CHOSEN_RGB, DEPARTURE_RGB, Sweep, default_every


def _entry(departure: str, effort: float, reached: bool = True) -> dict[str, object]:
    return {"departure": departure, "effort": effort, "reached": reached, "points": [[0.0, 0.0], [1.0, 1.0]]}


def test_the_sweep_marks_the_best_and_has_no_bar_without_a_route() -> None:
    entries = [_entry("2024-01-01T12:00:00Z", 5.0), _entry("2024-01-02T12:00:00Z", 3.0), _entry("2024-01-03T12:00:00Z", 0.0, reached=False)]
    sweep = Sweep.of_answer({"departures": entries, "best": [entries[1]], "latest": []}, geographic=True)
    assert sweep.best == 1
    assert sweep.efforts()[:2] == (5.0, 3.0) and math.isnan(sweep.efforts()[2])
    assert sweep.colors(chosen=0) == [CHOSEN_RGB, BEST_RGB, DEPARTURE_RGB]
    assert sweep.describe(1) == "2024-01-02 12:00: effort 3 m²/s (the best)" and "no route" in sweep.describe(2)
    none = Sweep.of_answer({"departures": entries[2:], "best": [None], "latest": []}, geographic=True)
    assert none.best is None and none.colors(None) == [DEPARTURE_RGB]
    assert default_every(["2024-01-01T12:00:00Z", "2024-01-31T12:00:00Z"], 11) == 3 * 86400.0


def test_a_point_of_the_bar_chart_is_its_bar_and_the_image_draws_each_bar() -> None:
    chart = BarChart(x0=10.0, y0=-40.0, width=100.0, height=30.0, values=(5.0, 10.0, math.nan, 2.5))
    # Four slots of 25 units: a click anywhere in a slot's column (above its bar too) is that bar.
    assert [chart.bar_at(x, -39.0) for x in (10.0, 34.9, 35.0, 60.0, 109.9)] == [0, 0, 1, 2, 3]
    assert chart.bar_at(9.9, -30.0) is None and chart.bar_at(50.0, -9.9) is None and chart.bar_at(110.0, -30.0) is None
    # The tallest bar rises to 80 % of the height; the others in proportion; NaN has none.
    assert [chart.bar_height(k) for k in range(4)] == [12.0, 24.0, 0.0, 6.0]
    assert chart.bar_center(1) == (47.5, -28.0) and chart.bar_at(*chart.bar_center(3)) == 3
    # Efforts a few percent apart: the bars rise from below the smallest by half the spread, so they differ.
    close = BarChart(0.0, 0.0, 30.0, 15.0, (100.0, 90.0, 95.0))
    assert close.floor == 85.0 and [round(close.bar_height(k), 9) for k in range(3)] == [12.0, 4.0, 8.0]
    image = chart.image([(255, 0, 0), (0, 255, 0), (0, 0, 255), (9, 9, 9)], px_per_unit=1.0)
    assert image.shape == (30, 100, 4)
    column = image[:, 12, :3]  # the middle of slot 0, row 0 at the bottom
    red = np.all(column == (255, 0, 0), axis=1)
    assert red[2:14].all() and not red[14:].any()  # 12 rows above the 2-row axis line
    assert np.all(image[2:26, 37, :3] == (0, 255, 0)) and not np.any(np.all(image[:, 62, :3] == (0, 0, 255), axis=1))
