"""The compiled kernels' speed contracts: an exact inline expm1, and no reference counting in the step."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np
import pytest
from numba import njit

from app.domain.algorithms import tabular
from app.domain.fields.base import Bounds
from app.domain.fields.lamb import LambField, Vortex
from app.domain.navigation import kernels as k
from app.domain.navigation.vessel import Vessel
from app.domain.navigation.world import World


@njit
def _expm1_neg_all(a):  # type: ignore[no-untyped-def]
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        out[i] = k.expm1_neg(a[i])
    return out


def test_inline_expm1_is_within_one_ulp_of_libm() -> None:
    a = np.concatenate([np.logspace(-300, 0, 3000), np.linspace(0.0, k.EXPM1_SATURATED, 200_001), [0.5 * math.log(2), math.log(2)]])
    got = _expm1_neg_all(a)
    ref = np.expm1(-a)
    ulps = np.abs(got - ref) / np.spacing(np.abs(ref))
    assert ulps.max() <= 1.0
    # Beyond the threshold libm's answer is exactly -1, which is what the flow uses there.
    far = np.linspace(k.EXPM1_SATURATED, 1e4, 10_001)
    assert np.all(np.expm1(-far) == -1.0)


def _world() -> World:
    flow = LambField(Bounds(0, 120, 0, 100), (Vortex(30, 30, 10, -50, 0.1, 0.0), Vortex(70, 70, 10, 50)))
    return World(flow, (110.0, 90.0), Vessel())


def _refcount_calls(dispatcher: Any, *args: object) -> int:
    """NRT incref/decref calls in a fresh compilation of ``dispatcher`` with its own options."""
    options = {key: value for key, value in dispatcher.targetoptions.items() if key != "nopython"}
    fresh = njit(**options)(dispatcher.py_func)
    fresh(*args)
    ir = fresh.inspect_llvm(fresh.signatures[0])
    bodies = [b for b in re.split(r"\ndefine ", ir)[1:] if not b.split("(")[0].endswith(("@NRT_incref", "@NRT_decref"))]
    return sum(b.count("@NRT_incref") + b.count("@NRT_decref") for b in bodies)


@pytest.mark.parametrize("kernel", ["env_step", "segment_effort", "segment_blocked", "sample_start"])
def test_step_kernels_do_no_reference_counting(kernel: str) -> None:
    """Each array taken out of ``WorldArrays`` would cost an atomic incref/decref pair per sample."""
    a = _world().arrays
    args: dict[str, tuple[object, ...]] = {
        "env_step": (a, 10.0, 20.0, 3, 0, 0.0, k.REWARD_ENERGY),
        "segment_effort": (a, 10.0, 20.0, 12.0, 22.0, 5.0),
        "segment_blocked": (a, 10.0, 20.0, 12.0, 22.0, 10),
        "sample_start": (a, k.seed_state(0)),
    }
    assert _refcount_calls(getattr(k, kernel), *args[kernel]) == 0


def test_tabular_episode_loop_does_no_reference_counting() -> None:
    world = _world()
    a = world.arrays
    bins = tabular.time_bins(world, 4, (0.0, 30.0))
    q = np.zeros((4 * 5 * 6, 16))
    n = 3
    calls = _refcount_calls(
        tabular._run_episodes,
        a, q, 6, 5, bins, 0.0, 30.0, 0.5, 0.99, 0.1, False, k.REWARD_ENERGY, k.seed_state(0),
        np.zeros(n), np.zeros(n, dtype=np.bool_), np.zeros(n, dtype=np.int64), 0, n,
    )  # fmt: skip
    assert calls == 0
