"""Revision 0004: a database written with the old equirectangular frame keeps its places.

Rows are written at revision 0003 as the old code stored them (metres about the field's centre,
x = R cos(lat0) dlon, y = R dlat), then upgraded; on SQLite and PostgreSQL."""

from __future__ import annotations

import ast
import importlib.util
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sqlalchemy as sa
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from app.services.sources import NetcdfSource, geo_frame
from app.storage.blobs import put_blob
from app.storage.checkpoints import checkpoint_blob_id
from app.storage.db import make_engine, make_session_factory
from app.storage.migrate import upgrade
from app.storage.models import BatchRecord, Blob, FieldRecord, JobRecord
from tests.integration.conftest import Database, postgres_available
from tests.unit.currents_files import write_currents

MIGRATION = Path(__file__).resolve().parents[2] / "app/storage/migrations/versions/0004_conformal_frame.py"
OLD_R = 6_371_008.8
GOAL = (-44.5, -26.9)
START = (-45.6, -27.7)
ISLAND = [(-45.0, -27.3), (-44.8, -27.3), (-44.8, -27.1), (-45.0, -27.1)]


def old_xy(lonlat: list[tuple[float, float]] | tuple[float, float], lon0: float, lat0: float) -> list[list[float]]:
    p = np.asarray(lonlat, dtype=np.float64).reshape(-1, 2)
    m = np.deg2rad(1.0) * OLD_R
    return np.column_stack([(p[:, 0] - lon0) * m * np.cos(np.deg2rad(lat0)), (p[:, 1] - lat0) * m]).tolist()


def add_job_at_0003(session: Session, **values: Any) -> None:
    """A job row as revision 0003's table holds it (reflected from the database: today's model has
    columns later revisions add); the columns not given take the model's own defaults."""
    table = sa.Table("jobs", sa.MetaData(), autoload_with=session.connection())
    model = JobRecord.__table__.c
    row = dict(values)
    for column in table.columns:
        default = model[column.name].default if column.name in model else None
        if column.name not in row and default is not None:
            row[column.name] = default.arg(None) if callable(default.arg) else default.arg  # type: ignore[attr-defined]
    session.execute(table.insert().values(row))


@pytest.fixture(params=["sqlite", "postgresql"])
def engine(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Engine]:
    if request.param == "postgresql" and not postgres_available():
        pytest.skip("PostgreSQL at 127.0.0.1:5432 is unreachable")
    db = Database(request.param, tmp_path)
    request.addfinalizer(db.drop)
    engine = make_engine(db.url)
    upgrade(engine, "0003")
    yield engine
    engine.dispose()


def test_old_frame_rows_are_moved_to_the_conformal_frame_and_learned_jobs_retrain(engine: Engine, tmp_path: Path) -> None:
    path = write_currents(tmp_path / "currents.nc")
    data = path.read_bytes()
    source = NetcdfSource()
    prepared = source.build(source.spec({"bbox": [-46.0, -28.0, -44.0, -26.5], "time": "2024-03-01T11:00:00Z"}, data), data, 10**6)
    frame = geo_frame(prepared.flow)
    assert frame is not None
    lon0, lat0 = frame.lon0, frame.lat0
    corners = old_xy([(-46.0, -28.0), (-44.0, -26.5)], lon0, lat0)
    sessions = make_session_factory(engine)
    with sessions.begin() as session:
        blob = put_blob(session, "field", data)
        session.add(FieldRecord(
            id="f", spec_hash="h", name="old", source="netcdf", spec={**prepared.spec, "starts": old_xy(START, lon0, lat0)},
            bounds={"x_min": corners[0][0], "x_max": corners[1][0], "y_min": corners[0][1], "y_max": corners[1][1]},
            grid_shape=[2, 2], v_fm=9.0, geo={"lon0": lon0, "lat0": lat0}, data_blob_id=blob,
        ))  # fmt: skip
        session.flush()
        common = {"field_id": "f", "algorithm": "qlearning", "reward": "energy", "episodes": 100, "seed": 0, "vessel": {"speed": 1.0, "step_length": 5000.0},
                  "hyperparameters": {}, "max_steps": 200, "goal": old_xy(GOAL, lon0, lat0)[0], "obstacles": [old_xy(ISLAND, lon0, lat0)]}  # fmt: skip
        policy, curve = put_blob(session, "policy", b"old policy"), put_blob(session, "curve", b"old curve")
        session.add(BatchRecord(id="b", field_id="f", spec={}))
        session.flush()
        add_job_at_0003(session, id="learned", status="succeeded", attempts=1, episodes_done=100, env_steps=5000, goal_rate=1.0,
                        policy_blob_id=policy, curve_blob_id=curve, batch_id="b", **common)  # fmt: skip
        add_job_at_0003(session, id="failed", status="failed", attempts=3, error="boom", **common)
        add_job_at_0003(session, id="running", status="running", attempts=2, worker_id="w", episodes_done=40, **common)
        for job_id in ("learned", "running"):
            session.add(Blob(id=checkpoint_blob_id(job_id), kind="checkpoint", content_type="application/octet-stream", size=3, data=b"old"))

    upgrade(engine)

    with sessions() as session:
        field = session.get(FieldRecord, "f")
        assert field is not None
        assert field.bounds == pytest.approx(prepared.flow.bounds.to_dict())
        assert field.grid_shape == [prepared.flow.y.size, prepared.flow.x.size]  # type: ignore[attr-defined]
        assert field.v_fm == pytest.approx(prepared.flow.max_speed(), rel=1e-6)  # type: ignore[attr-defined]  # the native nodes' peak, as the import finds it
        assert field.geo == pytest.approx({"lon0": lon0, "lat0": lat0})
        assert frame.to_lonlat(np.asarray(field.spec["starts"]))[0] == pytest.approx(START, abs=1e-9)
        jobs = {job.id: job for job in session.scalars(select(JobRecord))}
        (copy_id,) = set(jobs) - {"learned", "failed", "running"}
        for job in jobs.values():
            assert frame.to_lonlat(np.asarray([job.goal]))[0] == pytest.approx(GOAL, abs=1e-9)
            assert frame.to_lonlat(np.asarray(job.obstacles[0])) == pytest.approx(np.asarray(ISLAND), abs=1e-9)
        learned, copy, failed, running = (jobs[k] for k in ("learned", copy_id, "failed", "running"))
        # a finished job never changes status: it keeps its record, loses the policy, and leaves its batch to a queued copy
        assert (learned.status, learned.attempts, learned.policy_blob_id, learned.curve_blob_id, learned.batch_id) == ("succeeded", 1, None, None, None)
        assert learned.error is not None and copy_id in learned.error
        assert (copy.status, copy.attempts, copy.episodes_done, copy.policy_blob_id, copy.batch_id, copy.worker_id) == ("queued", 0, 0, None, "b", None)
        assert (copy.algorithm, copy.seed, copy.episodes, copy.vessel, copy.max_steps) == ("qlearning", 0, 100, common["vessel"], 200)
        assert (running.status, running.attempts, running.episodes_done, running.worker_id) == ("queued", 0, 0, None)  # running -> queued
        assert (failed.status, failed.attempts, failed.error) == ("failed", 3, "boom")
        remaining = set(session.scalars(select(Blob.id)))
        assert remaining == {blob}  # the old policy, curve and checkpoints are gone; the field's NetCDF stays


def test_the_migration_is_frozen() -> None:
    """0004 imports no live code: the product's import may change without changing what the revision did."""
    tree = ast.parse(MIGRATION.read_text())
    modules = [node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    modules += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names]
    assert modules and not [m for m in modules if m == "app" or m.startswith("app.")]


def _migration() -> Any:
    spec = importlib.util.spec_from_file_location("migration_0004", MIGRATION)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize(
    ("file", "request_"),
    [
        ({}, {"time": "2024-03-01T11:00:00Z"}),
        ({}, {"time": "2024-03-01T10:20:00Z", "depth": 3.0}),
        ({}, {"time_start": "2024-03-01T10:00:00Z", "time_end": "2024-03-01T11:30:00Z"}),
        ({"lon360": True, "descending_lat": True, "packed": True, "land": [(-45.0, -27.0)]}, {"time": "2024-03-01T12:00:00Z"}),
        ({"times": ("2024-03-01T11:00",), "time_dim": False, "depths": None}, {}),
    ],
)
def test_the_frozen_import_keeps_the_nodes_the_product_keeps(tmp_path: Path, file: dict[str, Any], request_: dict[str, Any]) -> None:
    """The migration's copy of the node selection gives the live import's grid and peak speed (time, window, depth,
    0-360 and descending axes, packed data with land, a file without time or depth)."""
    data = write_currents(tmp_path / "c.nc", **file).read_bytes()
    source = NetcdfSource()
    spec = source.spec({"bbox": [-45.6, -27.7, -44.4, -26.8], **request_}, data)
    flow = source.build(spec, data, 10**6).flow
    rows, columns, peak = _migration().native_grid(data, spec)
    assert (rows, columns) == (flow.y.size, flow.x.size)  # type: ignore[attr-defined]
    assert peak == pytest.approx(flow.max_speed(), rel=1e-6)  # type: ignore[attr-defined]
