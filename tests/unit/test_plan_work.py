"""Issue 18: route work on a time-varying field is bounded: the timed search's label store, replan's
planners (one snapshot at a time, every start in step), and a cancel flag that stops a search.

Each test failed on the code before the fix (the label store ran out silently as "no route", a
replan kept every snapshot's planner, and nothing could stop a search)."""

from __future__ import annotations

import gc
import threading
import time

import numpy as np
import pytest

from app.domain.algorithms.cancel import CancelFlag
from app.domain.algorithms.planner import Planner
from app.domain.algorithms.strategies import Strategy, StrategyPlanner
from app.domain.algorithms.timed import TimedConfig, TimedPlanner
from app.domain.errors import Cancelled, InvalidInput
from app.domain.fields.base import Bounds
from app.domain.fields.lamb import LambField, Vortex
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World


def drifting_world(step: float = 3.0, speed: float = 1.0) -> World:
    """The Exp 1 box with one vortex drifting north."""
    flow = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50), Vortex(70, 20, 10, 50, 0.0, 0.5)))
    return World(flow, (100.0, 50.0), Vessel(speed=speed, step_length=step))


def test_a_full_label_store_is_an_error_not_a_missing_route() -> None:
    world = drifting_world()
    planner = TimedPlanner(world, TimedConfig(max_labels=5_000))
    with pytest.raises(InvalidInput) as refused:
        planner.route(np.array([10.0, 20.0]), world.start_time)
    assert refused.value.field == "vessel.step_length" and "5000 labels" in refused.value.reason
    assert planner.last_stored <= 5_000  # the store never grew past its bound
    assert TimedPlanner(world).route(np.array([10.0, 20.0]), world.start_time).reached  # the same search within the default bound


def test_a_set_cancel_flag_stops_a_search_within_a_fraction_of_a_second() -> None:
    world = drifting_world(step=1.5)
    planner = TimedPlanner(world)
    planner.route(np.array([95.0, 50.0]), world.start_time)  # compiled, and the short search is not cancelled
    cancel = CancelFlag()
    timer = threading.Timer(0.3, cancel.set)
    started = time.monotonic()
    timer.start()
    with pytest.raises(Cancelled):
        planner.route(np.array([10.0, 20.0]), world.start_time, cancel=cancel)
    assert time.monotonic() - started < 1.5
    with pytest.raises(Cancelled):  # already set: the strategies stop between starts too
        StrategyPlanner(world, Strategy.STATIC).routes(np.array([[10.0, 20.0], [12.0, 80.0]]), world.start_time, cancel=cancel)


def live_planners() -> int:
    """Planners alive in this process. ``type(o)``, not ``isinstance``: isinstance asks a weak proxy for its
    referent's class, and a dead proxy among the process's objects raises ReferenceError (seen in CI)."""
    gc.collect()
    return sum(issubclass(type(o), Planner) for o in gc.get_objects())


def test_replan_moves_every_start_in_step_and_keeps_no_planner() -> None:
    """A slow vessel re-plans many times: each snapshot's search is dropped before the next (the old
    code kept one per re-plan), and routing all starts at once gives each start's own route."""
    world = drifting_world(step=6.0, speed=0.01)
    starts = np.array([[10.0, 20.0], [95.0, 45.0]])  # far and near: they finish at different re-plans
    before = live_planners()
    planner = StrategyPlanner(world, Strategy.REPLAN, replan_every=1_000.0)
    together = planner.routes(starts, world.start_time)
    assert live_planners() == before, "a replan kept its snapshots' planners"
    alone = [StrategyPlanner(world, Strategy.REPLAN, replan_every=1_000.0).route(s, world.start_time) for s in starts]
    for a, b in zip(together, alone, strict=True):
        assert a.reached and b.reached
        np.testing.assert_array_equal(a.points, b.points)
        assert a.effort == b.effort
    # The slow vessel took many re-plans: each leg of 10 m (0.01 m/s x 1000 s) is one.
    legs = np.hypot(*np.diff(together[0].points, axis=0).T).sum() / 10.0
    assert legs > 5
