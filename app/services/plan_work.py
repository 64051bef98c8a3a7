"""Planner work caps: a route query is refused (422 naming the knob) before any search starts when its
estimated work (``app/domain/algorithms/work.py``) is over ``max_plan_work`` (FLOWROUTE_MAX_PLAN_WORK),
or a time-dependent search would store more labels than its bound."""

from __future__ import annotations

from app.domain.algorithms.planner import Planner
from app.domain.algorithms.strategies import Strategy
from app.domain.algorithms.work import StrategyWork, build_work
from app.domain.errors import InvalidInput

LIMIT = "FLOWROUTE_MAX_PLAN_WORK"


def _amount(work: float) -> str:
    return f"{work:.3g}" if work < 10**300 else "over 1e300"  # a float cannot hold it: 1e-300 m steps


def check_build_work(limit: int, planner: Planner) -> None:
    """Refuse a static build that would hold a core for long (a tiny ``vessel.step_length`` on a large field)."""
    work = build_work(planner)
    if work > limit:
        step = planner.world.vessel.step_length
        raise InvalidInput(
            "vessel.step_length",
            f"{step:g} m is too fine for this field: the planner would need {_amount(work)} collision samples, "
            f"over the limit of {limit:.3g} ({LIMIT}); use a longer step",
        )


def check_strategy_work(limit: int, work: StrategyWork, starts_key: str = "starts", replan_key: str = "vessel.speed") -> None:
    """Refuse ``work`` (a strategy's routes on a time-varying field) over ``limit``, naming what drives it:
    ``vessel.step_length`` when one search or build is over it alone (or its labels over their bound),
    ``replan_key`` when the re-plans are (a slow vessel: ``vessel.speed`` in /plan, ``strategy`` where the
    vessel is a job's), else ``starts_key`` with how many starts would pass."""
    search = work.search
    lattice = f"a {search.nx} x {search.ny} time-dependent lattice"
    if search.labels > search.label_bound:
        raise InvalidInput(
            "vessel.step_length",
            f"the step is too fine for this field: the time-dependent search on {lattice} would store about "
            f"{search.labels:.3g} labels ({search.label_megabytes:.0f} MB), over its bound of {search.label_bound:.3g}; use a longer step",
        )
    for one, what in ((search.work, "one time-dependent search"), (work.build if work.builds else 0, "one planner build")):
        if one > limit:
            raise InvalidInput(
                "vessel.step_length",
                f"the step is too fine for this field: {what} on {lattice} would need {_amount(one)} units of work, "
                f"over the limit of {limit:.3g} ({LIMIT}); use a longer step",
            )
    if work.total <= limit:
        return
    builds = work.builds * work.build
    allowed = max(0, (limit - builds) // search.work)
    if work.strategy is Strategy.REPLAN and (builds >= work.starts * search.work or allowed == 0):
        raise InvalidInput(
            replan_key,
            f"strategy replan plans again every {work.replan_every:g} s: a route up to {work.route_bound_m / 1000:.4g} km long "
            f"needs up to {work.builds} re-plans of {work.build:.3g} units of work each, over the limit of {limit:.3g} ({LIMIT}); "
            "use a faster vessel or strategy timed",
        )
    if allowed == 0:
        raise InvalidInput(
            "vessel.step_length",
            f"the step is too fine for this field: a planner build and a time-dependent search on {lattice} need "
            f"{_amount(work.total)} units of work, over the limit of {limit:.3g} ({LIMIT}); use a longer step or strategy timed",
        )
    raise InvalidInput(
        starts_key,
        f"{work.starts} starts of strategy {work.strategy.value} need {_amount(work.total)} units of work "
        f"(a time-dependent search of {search.work:.3g} each), over the limit of {limit:.3g} ({LIMIT}); "
        f"at most {allowed} starts on this field and step",
    )
