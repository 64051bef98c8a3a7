"""The viewer's departure chart and list (frontend/departures.py): the best marked, gaps where no route arrives."""

from __future__ import annotations

import math

from frontend.departures import BEST_MARK, Sweep, default_every


def _entry(departure: str, effort: float, reached: bool = True) -> dict[str, object]:
    return {"departure": departure, "effort": effort, "reached": reached, "points": [[0.0, 0.0], [1.0, 1.0]]}


def test_the_chart_marks_the_best_and_leaves_gaps() -> None:
    entries = [_entry("2024-01-01T12:00:00Z", 5.0), _entry("2024-01-02T12:00:00Z", 3.0), _entry("2024-01-03T12:00:00Z", 0.0, reached=False)]
    sweep = Sweep.of_answer({"departures": entries, "best": [entries[1]], "latest": []}, geographic=True)
    assert sweep.best == 1
    labels = sweep.labels()
    assert [label.endswith(BEST_MARK) for label in labels] == [False, True, False] and "no route" in labels[2]
    (x, effort, best), unit = sweep.chart(origin=1704110400.0)  # 2024-01-01T12:00:00Z
    assert unit == "h" and list(x) == [0.0, 24.0, 48.0]
    assert effort[:2].tolist() == [5.0, 3.0] and math.isnan(effort[2])
    assert math.isnan(best[0]) and best[1] == 3.0 and math.isnan(best[2])
    none = Sweep.of_answer({"departures": entries[2:], "best": [None], "latest": []}, geographic=True)
    assert none.best is None and not any(label.endswith(BEST_MARK) for label in none.labels())
    assert default_every(["2024-01-01T12:00:00Z", "2024-01-31T12:00:00Z"], 11) == 3 * 86400.0
