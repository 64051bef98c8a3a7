"""Shared fixtures: small worlds with known answers, and the paper's scenarios; how the suite
runs in parallel (pytest-xdist, see ``pytest_collection_modifyitems`` and ``alone``)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import secrets
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.domain.fields import Bounds, GriddedField
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"

# Ray 2.61 turns token authentication on by default and `ray start --head` refuses to start
# without a token: one token for every Ray head, server and worker this test session starts.
os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(32))

LOCKS = "FLOWROUTE_TEST_LOCKS"
"""The folder of this run's ``alone`` locks, made by the xdist controller for its workers."""


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("numprocesses", None) and not hasattr(config, "workerinput"):
        os.environ[LOCKS] = tempfile.mkdtemp(prefix="flowroute-pytest-")  # the workers start after this


def pytest_unconfigure(config: pytest.Config) -> None:
    if not hasattr(config, "workerinput") and LOCKS in os.environ:
        shutil.rmtree(os.environ.pop(LOCKS), ignore_errors=True)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The xdist groups (``--dist loadgroup``), so that each expensive session or module fixture
    starts on one worker only: the tests on the long-lived server of one backend (``service``)
    share a worker, and so do those on the private PostgreSQL and Ray of tests/production, and the
    browser modules (their shared server and Chromium, marked ``xdist_group("browser")``); every
    other module runs whole on one worker (its module-scoped servers); a module marked ``spread``
    (each test starts its own servers and workers) is shared out test by test."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        callspec = getattr(item, "callspec", None)
        if callspec is not None and "service" in callspec.params:
            item.add_marker(pytest.mark.xdist_group(f"service-{callspec.params['service']}"))
        elif {"postgres", "ray_cluster"} & set(item.fixturenames):
            item.add_marker(pytest.mark.xdist_group("cluster"))
        elif item.get_closest_marker("spread") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@contextlib.contextmanager
def _flock(path: Path, mode: int) -> Iterator[None]:
    with path.open("a") as f:
        fcntl.flock(f, mode)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[None]:
    """Under xdist, a test marked ``alone`` waits for the other workers' current tests and holds
    them off until it is done: its set-up, call and tear-down share the machine with nothing but
    idle servers. Outermost (before pytest-timeout's timer starts), so the wait is not timed."""
    folder = os.environ.get(LOCKS)
    if folder is None or not hasattr(item.config, "workerinput"):
        yield
        return
    mode = fcntl.LOCK_EX if item.get_closest_marker("alone") else fcntl.LOCK_SH
    held = contextlib.ExitStack()
    with _flock(Path(folder) / "turnstile", fcntl.LOCK_EX):  # no test slips in while an ``alone`` one waits
        held.enter_context(_flock(Path(folder) / "room", mode))
    with held:
        yield


DEFAULT_BOUNDS = Bounds(0, 40, 0, 30)


def uniform_field(
    u: float, v: float, bounds: Bounds = DEFAULT_BOUNDS, spacing: float = 1.0, corner_speed: float | None = None
) -> GriddedField:
    """A gridded field with the same current everywhere (optionally one faster corner node).

    The fast corner raises ``V_fm`` and with it the blocked-step penalty ``(2 V_fm)^2 dt``: in a
    weak uniform current hugging a wall would otherwise be the cheapest thing to do.
    """
    x = np.arange(bounds.x_min, bounds.x_max + spacing / 2, spacing)
    y = np.arange(bounds.y_min, bounds.y_max + spacing / 2, spacing)
    uu = np.full((y.size, x.size), u)
    if corner_speed is not None:
        uu[-1, 0] = corner_speed
    return GriddedField(x, y, uu, np.full((y.size, x.size), v))


@pytest.fixture
def exp1_path() -> Path:
    return SCENARIOS / "paper-exp1.json"


@pytest.fixture
def exp2_path() -> Path:
    return SCENARIOS / "paper-exp2.json"


@pytest.fixture
def corridor_world() -> World:
    """A 30 x 12 m corridor with a gentle eastward current and a wall leaving a gap at the top."""
    field = uniform_field(0.2, 0.0, Bounds(0, 30, 0, 12), corner_speed=0.9)
    wall = np.array([[14.0, -1.0], [16.0, -1.0], [16.0, 8.0], [14.0, 8.0]])
    return World(field, (27.0, 3.0), Vessel(speed=1.0, step_length=1.5), (wall,), max_steps=60)


@pytest.fixture
def channel_world() -> World:
    """A straight 36 x 6 m channel with a 0.2 m/s following current: goal at the far end."""
    field = uniform_field(0.2, 0.0, Bounds(0, 36, 0, 6), corner_speed=0.9)
    return World(field, (33.0, 3.0), Vessel(speed=1.0, step_length=1.5), max_steps=60)
