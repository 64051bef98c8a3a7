"""What the viewer knows and shows, as plain data: fields, jobs, the selection, starts, routes, curves.

No viser here: every method reads or writes this state through ``FlowRouteClient`` (the HTTP
API), so the logic is tested against a real server without a browser
(``tests/integration/test_viewer_state.py``). ``frontend.scene`` draws it and ``frontend.gui``
shows its text; ``frontend.app`` holds the lock that serialises them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from frontend import charts, colors, formats, mapframe, tables
from frontend import timeline as tl
from frontend.client import JSON, ApiError, FlowRouteClient

Start = tuple[float, float]
GRID_CACHE = 8
"""Grids kept per shown time: scrubbing back and forth over the snapshots costs no new request."""
SHORT_NAMES = {"qlearning": "Q", "sarsa": "SARSA", "dqn": "DQN", "dueling_dqn": "Duel", "pqn": "PQN"}
PAPER_START_FRACTIONS = ((10 / 120, 20 / 100), (12 / 120, 80 / 100), (20 / 120, 85 / 100), (80 / 120, 10 / 100))


def default_starts(field: JSON) -> list[Start]:
    """The field's own starts (its scenario's), else the paper's Exp 1 starts as fractions of the workspace,
    so a new field shows routes at once."""
    if field.get("starts"):
        return [(float(x), float(y)) for x, y in field["starts"]]
    frame = mapframe.MapFrame.from_bounds(field["bounds"])
    return [(frame.x_min + fx * frame.width, frame.y_min + fy * frame.height) for fx, fy in PAPER_START_FRACTIONS]


def field_label(field: JSON) -> str:
    return f"{field['name'] or field['source']} · {str(field['id'])[:8]}"


def job_kind(job: JSON) -> str:
    return f"{job['algorithm']}/{job['reward']}"


def job_label(job: JSON) -> str:
    return f"{job_kind(job)} seed {job['seed']} · {str(job['id'])[:8]}"


def route_label(job: JSON) -> str:
    """Short enough for a table column: ``Q·energy s0``."""
    return f"{SHORT_NAMES.get(job['algorithm'], job['algorithm'])}·{job['reward']} s{job['seed']}"


@dataclass
class Selection:
    """The jobs whose routes are drawn: one job, or every succeeded job of a batch."""

    label: str
    jobs: list[JSON]
    batch_id: str | None = None


def build_selections(jobs: Sequence[JSON]) -> dict[str, Selection]:
    """Batches first (all their trained seeds together), then single jobs, newest first."""
    done = sorted((j for j in jobs if j["status"] == "succeeded"), key=lambda j: str(j.get("created_at", "")), reverse=True)
    out: dict[str, Selection] = {}
    batches: dict[str, list[JSON]] = {}
    for job in done:
        if job.get("batch_id"):
            batches.setdefault(str(job["batch_id"]), []).append(job)
    for batch_id, members in batches.items():
        label = f"batch {batch_id[:8]} · {len(members)} jobs"
        out[label] = Selection(label, members, batch_id)
    for job in done:
        out[job_label(job)] = Selection(job_label(job), [job])
    return out


@dataclass(frozen=True)
class Series:
    """One line of the learning-curve chart; a +1 std line's ``band_of`` is the chart index (x = 0) of the
    -1 std line its band fills down to."""

    label: str
    values: mapframe.FloatArray
    rgb: tuple[int, int, int]
    width: float = 2.0
    alpha: float = 1.0
    band_of: int | None = None


@dataclass(frozen=True)
class Chart:
    """The learning curves of the selection on one episode axis (no NaN: see ``charts.shared_episode_axis``)."""

    episodes: mapframe.FloatArray
    series: list[Series] = field(default_factory=list)


@dataclass(frozen=True)
class JobsUpdate:
    """What a new job list changed: the statuses (progress text) and the selected jobs (routes, curves)."""

    statuses: bool
    selection: bool


class ViewerState:
    """The viewer's data. Not thread-safe by itself: ``frontend.app.Viewer`` calls it under one lock."""

    def __init__(self, api: FlowRouteClient) -> None:
        self.api = api
        self.fields: list[JSON] = []
        self.field: JSON | None = None
        self.grid: mapframe.FieldGrid | None = None
        self.frame = mapframe.MapFrame(0.0, 0.0, mapframe.SCENE_SPAN, mapframe.SCENE_SPAN)
        self.jobs: list[JSON] = []
        self.selections: dict[str, Selection] = {}
        self.selected = ""
        self.starts: list[Start] = []
        self.routes: dict[str, list[JSON]] = {}
        self.planner_routes: list[JSON] = []
        self._planner_cache: dict[str, JSON] = {}
        self.axis: tl.TimeAxis | None = None
        """The time slider's axis; None on a field with one time (no slider)."""
        self.time: float | None = None
        """The shown time, field seconds: the field and the vessels are drawn at it."""
        self.departure: float | None = None
        """When routes leave, field seconds; None: the API's default, the field's first time."""
        self.changes_in_time = False
        """Whether the field's flow changes in time (the API's ``time_varying``): several snapshots, or an analytic
        field that drifts (listed with its one reference time)."""
        self._grids: dict[float, mapframe.FieldGrid] = {}

    # --- fields ------------------------------------------------------------------------

    @property
    def field_labels(self) -> list[str]:
        return [field_label(f) for f in self.fields]

    @property
    def geographic(self) -> bool:
        return self.grid is not None and self.grid.geographic

    @property
    def geographic_field(self) -> bool:
        """Times are ISO-8601 on geographic fields (``geo`` set), seconds on metric ones."""
        return self.field is not None and self.field.get("geo") is not None

    def set_fields(self, fields: list[JSON]) -> JSON | None:
        """Take a new field list; returns the field to show when the current one is gone (or none is shown)."""
        self.fields = fields
        if fields and (self.field is None or self.field["id"] not in {f["id"] for f in fields}):
            return fields[0]
        return None

    def field_by_label(self, label: str) -> JSON | None:
        return next((f for f in self.fields if field_label(f) == label), None)

    def select_field(self, field: JSON) -> None:
        """Show ``field``: its grid, its own default starts, no jobs until ``apply_jobs``."""
        nx, ny = mapframe.grid_request_shape(field["bounds"])
        self.grid = self.api.grid(field["id"], nx, ny)
        self.field = field
        self.frame = mapframe.MapFrame.from_bounds(field["bounds"])
        self.starts = default_starts(field)
        self.routes, self.planner_routes = {}, []
        self.jobs, self.selections, self.selected = [], {}, ""
        self.changes_in_time = bool(field.get("time_varying"))
        self.axis = tl.TimeAxis.of_field(field, self.geographic_field, changes_in_time=self.changes_in_time)
        self.time = self.axis.first if self.axis else None
        self.departure = None
        self._grids = {} if self.time is None else {self.time: self.grid}

    # --- time --------------------------------------------------------------------------

    def set_time(self, seconds: float) -> bool:
        """Show the field at ``seconds`` (clamped to the axis); False if nothing changed (no slider, same time)."""
        if self.axis is None or self.field is None:
            return False
        seconds = min(max(float(seconds), self.axis.first), self.axis.last)
        if seconds == self.time:
            return False
        if seconds not in self._grids:
            nx, ny = mapframe.grid_request_shape(self.field["bounds"])
            if len(self._grids) >= GRID_CACHE:
                self._grids.pop(next(iter(self._grids)))
            self._grids[seconds] = self.api.grid(self.field["id"], nx, ny, tl.to_api(seconds, self.geographic_field))
        self.time, self.grid = seconds, self._grids[seconds]
        return True

    def time_text(self, seconds: float | None) -> str:
        """A field time as the panel shows it; None is the field's first time."""
        if seconds is None:
            first = (self.field or {}).get("times") or [0.0]
            seconds = tl.to_seconds(first[0])
        return tl.time_text(seconds, self.geographic_field)

    def time_markdown(self) -> str:
        """The panel's line under the slider: the shown time and the departure, in the field's units."""
        if self.axis is None or self.time is None:
            return ""
        zone = " UTC" if self.geographic_field else ""
        end = self.axis.data_end
        past = " (past the data: the last snapshot's flow)" if end is not None and self.time > end else ""
        return f"Shown: **{self.time_text(self.time)}{zone}**{past}  \nRoutes leave at **{self.time_text(self.departure)}{zone}**."

    def depart_at_shown_time(self) -> str:
        """Routes leave at the shown time from now on: every route is asked again; returns the status line."""
        if self.time is None:
            return "This field has one time: routes leave at it."
        end = None if self.axis is None else self.axis.data_end
        if end is not None and self.time > end:  # the API refuses a departure after the data
            last = self.time_text(end)
            return f"Routes leave within the data only: move the slider to {last} or before (routes still leave at {self.time_text(self.departure)})."
        self.departure = self.time
        message = self.query_routes()
        return message or f"Routes leave at {self.time_text(self.departure)}."

    def extend_axis(self) -> bool:
        """Let the slider reach the latest arrival of the drawn routes (past the data the flow holds its last
        snapshot); True if the axis changed."""
        if self.field is None or self.axis is None:
            return False
        arrivals = [tl.to_seconds(p["arrival"]) for _, paths in self.drawn_routes() for p in paths]
        arrivals += [tl.to_seconds(p["arrival"]) for p in self.planner_routes]
        axis = tl.TimeAxis.of_field(self.field, self.geographic_field, max(arrivals, default=None), changes_in_time=self.changes_in_time)
        changed = axis != self.axis
        self.axis = axis
        return changed

    def vessels(self) -> list[tuple[Start, tuple[int, int, int]]]:
        """Each drawn route's vessel at the shown time (m) with its route colour; none without a time axis."""
        if self.time is None:
            return []
        out: list[tuple[Start, tuple[int, int, int]]] = []
        for job, paths in self.drawn_routes():
            rgb = colors.route_color(job["algorithm"], job["reward"])
            out += [(tl.vessel_position(p["points"], tl.point_times(p), self.time), rgb) for p in paths if p["points"]]
        out += [
            (tl.vessel_position(p["points"], tl.point_times(p), self.time), colors.PLANNER_RGB)
            for p in self.planner_routes
            if p["points"]
        ]
        return out

    def _departure_api(self) -> str | float | None:
        return None if self.departure is None else tl.to_api(self.departure, self.geographic_field)

    # --- jobs --------------------------------------------------------------------------

    def fetch_jobs(self) -> tuple[str, list[JSON]] | None:
        """The current field's id and its job list, read from the API (call without the lock held)."""
        if self.field is None:
            return None
        field_id = str(self.field["id"])
        return field_id, self.api.jobs(field_id=field_id)

    def apply_jobs(self, field_id: str, jobs: list[JSON], force: bool = False) -> JobsUpdate | None:
        """Take a job list fetched for ``field_id``; None if the field changed meanwhile (the list is stale:
        applying it used to put the old field's jobs back and refuse the new field's starts)."""
        if self.field is None or self.field["id"] != field_id:
            return None
        before = {j["id"]: j["status"] for j in self.jobs}
        selected_before = [j["id"] for j in self.selected_jobs()]
        self.jobs = jobs
        statuses = before != {j["id"]: j["status"] for j in jobs}
        if not (force or statuses):
            return JobsUpdate(False, False)
        self.selections = build_selections(jobs)
        if self.selected not in self.selections:
            self.selected = next(iter(self.selections), "")
        return JobsUpdate(statuses, force or [j["id"] for j in self.selected_jobs()] != selected_before)

    def select(self, label: str) -> None:
        self.selected = label
        self.routes = {}

    def selected_jobs(self) -> list[JSON]:
        selection = self.selections.get(self.selected)
        return selection.jobs if selection else []

    @property
    def is_batch(self) -> bool:
        selection = self.selections.get(self.selected)
        return selection is not None and selection.batch_id is not None

    def obstacles(self) -> list[list[list[float]]]:
        """The selected jobs' obstacle polygons (m), each once."""
        seen: dict[str, list[list[float]]] = {}
        for job in self.selected_jobs():
            for poly in job.get("obstacles") or []:
                seen.setdefault(repr(poly), poly)
        return list(seen.values())

    def progress_markdown(self) -> str:
        active = [j for j in self.jobs if j["status"] in ("queued", "running")]
        lines = []
        for job in active:
            p = job.get("progress") or {}
            done, total = int(p.get("episodes_done") or 0), int(p.get("episodes_total") or job.get("episodes") or 0)
            ret = p.get("smoothed_return")
            ret_text = f", return {ret:.4g}" if isinstance(ret, int | float) else ""
            lines.append(f"- {job_label(job)}: **{job['status']}** {done}/{total} episodes{ret_text}")
        failed = sum(j["status"] == "failed" for j in self.jobs)
        return "\n".join([f"{len(self.jobs)} jobs on this field, {len(active)} active, {failed} failed.", *lines])

    def chart(self) -> Chart | None:
        """Learning curves of the selection: one line per job, or for a batch per algorithm/reward the seed
        mean with a +-1 std band."""
        jobs = self.selected_jobs()
        if not jobs:
            return None
        curves = {job["id"]: self.api.curve(job["id"]) for job in jobs}
        x = charts.shared_episode_axis([c["episodes"] for c in curves.values()])

        def resampled(job: JSON) -> mapframe.FloatArray:
            return charts.resample_curve(curves[job["id"]]["episodes"], curves[job["id"]]["smoothed"], x)

        series: list[Series] = []
        if self.is_batch:
            groups: dict[str, list[JSON]] = {}
            for job in jobs:
                groups.setdefault(job_kind(job), []).append(job)
            for kind, members in groups.items():
                rgb = colors.route_color(members[0]["algorithm"], members[0]["reward"])
                mean, lo, hi = charts.seed_band([resampled(j) for j in members])
                k = len(series) + 1  # the mean's chart index: uPlot counts the x axis as series 0
                series += [
                    Series(f"{kind} (mean of {len(members)})", mean, rgb),
                    Series("-1 std", lo, rgb, 1.0, 0.3),
                    Series("+1 std", hi, rgb, 1.0, 0.3, band_of=k + 1),
                ]
        else:
            series = [Series(route_label(job), resampled(job), colors.route_color(job["algorithm"], job["reward"])) for job in jobs]
        return Chart(x, series)

    # --- routes ------------------------------------------------------------------------

    def query_routes(self) -> str | None:
        """Ask the API for every selected job's routes and the planner's from the current starts.

        A start the API refuses (422: inside an obstacle or land, outside the workspace) is
        dropped, so one bad start never hides the others; returns the API's message then.
        """
        jobs = self.selected_jobs()
        self.routes, self.planner_routes = {}, []
        if not jobs or not self.starts:
            return None
        message = None
        try:
            for job in jobs:
                self.routes[job["id"]] = self.api.paths(job["id"], self.starts, self._departure_api())
        except ApiError as exc:
            if exc.status != 422:
                raise
            self.starts = [s for s in self.starts if self.refusal(s) is None]
            message = f"Dropped a start the API refused: {exc.message}"
            for job in jobs:
                self.routes[job["id"]] = self.api.paths(job["id"], self.starts, self._departure_api()) if self.starts else []
        self.planner_routes = self._plan(jobs) if self.starts else []
        return message

    def refusal(self, start: Start) -> str | None:
        """The API's 422 message for a start on the selected job (inside an obstacle, outside the workspace), or None."""
        jobs = self.selected_jobs()
        if not jobs:
            return "select a trained job first"
        try:
            self.api.paths(jobs[0]["id"], [start])
        except ApiError as exc:
            if exc.status != 422:
                raise
            return exc.message
        return None

    def add_start(self, x: float, y: float) -> str:
        """A new start (m): checked by the API, then every selected job is routed from it; returns the status line."""
        where = formats.format_point((x, y), self.grid)
        if not self.selected_jobs():
            return "Select a trained job first."
        if (refusal := self.refusal((x, y))) is not None:
            return f"Start ({where}) refused: {refusal}"
        self.starts.append((x, y))
        message = self.query_routes()
        return message or f"Added a start at ({where})."

    def clear_starts(self) -> None:
        self.starts, self.routes, self.planner_routes = [], {}, []

    def _plan(self, jobs: Sequence[JSON]) -> list[JSON]:
        """Planner routes for each selected job's goal, obstacles and vessel, cached per start (the planner is the slow query)."""
        assert self.field is not None
        field_id = self.field["id"]

        def problem(job: JSON) -> str:
            return repr((field_id, job["goal"], job.get("obstacles"), job.get("vessel"), self.departure))

        missing: dict[str, tuple[JSON, list[Start]]] = {}
        for job in jobs:
            for start in self.starts:
                if repr((problem(job), start)) not in self._planner_cache:
                    missing.setdefault(problem(job), (job, []))[1].append(start)
        for job, starts in missing.values():
            paths = self.api.plan(field_id, job["goal"], job.get("obstacles") or [], starts, job.get("vessel"), self._departure_api())
            for start, path in zip(starts, paths, strict=True):
                self._planner_cache[repr((problem(job), start))] = path
        keys = dict.fromkeys(repr((problem(job), start)) for job in jobs for start in self.starts)
        return [self._planner_cache[key] for key in keys]

    def drawn_routes(self) -> list[tuple[JSON, list[JSON]]]:
        """(job, its routes) for each selected job with routes."""
        jobs = {j["id"]: j for j in self.selected_jobs()}
        return [(jobs[job_id], paths) for job_id, paths in self.routes.items() if job_id in jobs and paths]

    def route_rows(self) -> list[tables.RouteRow]:
        rows = [self._row(route_label(job), p) for job, paths in self.drawn_routes() for p in paths]
        return rows + [self._row("planner", p) for p in self.planner_routes]

    def _row(self, label: str, path: JSON) -> tables.RouteRow:
        start = formats.format_point(path["start"], self.grid)
        ratio = path.get("effort_ratio")
        return tables.RouteRow(
            label=label,
            start=start,
            departure=tl.time_text(tl.to_seconds(path["departure"]), self.geographic_field),
            arrival=tl.time_text(tl.to_seconds(path["arrival"]), self.geographic_field),
            effort=float(path["effort"]),
            time=float(path["time"]),
            distance=float(path["distance"]),
            steps=int(path["steps"]),
            reached=bool(path["reached"]),
            effort_ratio=None if ratio is None else float(ratio),
        )

    def legend(self) -> list[tuple[str, tuple[int, int, int]]]:
        kinds = {(j["algorithm"], j["reward"]): job_kind(j) for j in self.selected_jobs()}
        entries = [(label, colors.route_color(a, r)) for (a, r), label in kinds.items()]
        return [*entries, ("planner (reference)", colors.PLANNER_RGB)] if entries else []

    def goals(self) -> list[tuple[Start, float]]:
        """Each selected goal (m) once, with the marker radius (m): the vessel's step, or 3 % of the shorter side."""
        out: dict[Start, float] = {}
        for job in self.selected_jobs():
            radius = float((job.get("vessel") or {}).get("step_length") or 0.03 * min(self.frame.width, self.frame.height))
            out.setdefault((float(job["goal"][0]), float(job["goal"][1])), radius)
        return list(out.items())

    def inside(self, x: float, y: float) -> bool:
        f = self.frame
        return bool(f.x_min <= x <= f.x_min + f.width and f.y_min <= y <= f.y_min + f.height)

