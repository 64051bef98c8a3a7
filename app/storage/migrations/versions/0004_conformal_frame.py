"""geographic fields move to the conformal frame: metres stored in the old equirectangular frame are re-expressed

Until revision 0004 a geographic field's metres were equirectangular about its centre
(x = R cos(lat0) dlon, y = R dlat); the product now uses a conformal WGS84 Mercator frame
(app/domain/fields/projection.py), so the same metres name other places. For each geographic
field this re-imports its stored NetCDF (the frame is derived on load) for its bounds, grid
shape, peak speed and centre, and moves every stored point through lon/lat into the new frame:
the field's default starts and each job's goal and obstacles. A policy was learned on the old
frame's cells and would steer to the wrong places, so each job that has one (or was running) is
queued again with the same parameters: it trains anew, and nothing accepted is lost.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-20
"""

from collections.abc import Sequence
from typing import Any

import numpy as np
import sqlalchemy as sa
from alembic import op

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

OLD_EARTH_RADIUS_M = 6_371_008.8
"""The sphere of the old equirectangular frame."""

fields = sa.table(
    "fields", sa.column("id", sa.String), sa.column("spec", sa.JSON), sa.column("bounds", sa.JSON), sa.column("grid_shape", sa.JSON),
    sa.column("v_fm", sa.Float), sa.column("geo", sa.JSON), sa.column("data_blob_id", sa.String),
)  # fmt: skip
jobs = sa.table(
    "jobs", sa.column("id", sa.String), sa.column("field_id", sa.String), sa.column("status", sa.String), sa.column("goal", sa.JSON),
    sa.column("obstacles", sa.JSON), sa.column("policy_blob_id", sa.String), sa.column("curve_blob_id", sa.String),
    *(sa.column(name) for name in ("attempts", "worker_id", "heartbeat_at", "episodes_done", "env_steps", "smoothed_return",
      "progress_goal_rate", "error", "started_at", "finished_at", "wall_seconds", "final_return", "goal_rate", "cancel_requested")),
)  # fmt: skip
blobs = sa.table("blobs", sa.column("id", sa.String), sa.column("data", sa.LargeBinary))

RETRAIN = {
    "status": "queued", "attempts": 0, "worker_id": None, "heartbeat_at": None, "episodes_done": 0, "env_steps": 0,
    "smoothed_return": None, "progress_goal_rate": None, "error": None, "started_at": None, "finished_at": None,
    "wall_seconds": None, "final_return": None, "goal_rate": None, "cancel_requested": False, "policy_blob_id": None, "curve_blob_id": None,
}  # fmt: skip
"""A job queued afresh: what a new submission has."""


def old_to_lonlat(xy: Any, lon0: float, lat0: float) -> np.ndarray:
    """The old frame's inverse: metres about (lon0, lat0) -> degrees."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    m = np.deg2rad(1.0) * OLD_EARTH_RADIUS_M
    return np.column_stack([p[:, 0] / (m * np.cos(np.deg2rad(lat0))) + lon0, p[:, 1] / m + lat0])


def upgrade() -> None:
    from app.domain.fields.base import max_flow_speed
    from app.services.sources import geo_frame, load_flow  # the frame as the product now derives it
    from app.storage.checkpoints import checkpoint_blob_id

    connection = op.get_bind()
    for field in connection.execute(sa.select(fields).where(fields.c.geo.is_not(None))).mappings().all():
        if not field["geo"]:
            continue
        lon0, lat0 = float(field["geo"]["lon0"]), float(field["geo"]["lat0"])
        data = connection.scalar(sa.select(blobs.c.data).where(blobs.c.id == field["data_blob_id"]))
        flow = load_flow(field["spec"], data)
        frame = geo_frame(flow)
        assert frame is not None, field["id"]

        def move(xy: Any, lon0: float = lon0, lat0: float = lat0, frame: Any = frame) -> list[list[float]]:
            return [[float(c) for c in p] for p in frame.to_xy(old_to_lonlat(xy, lon0, lat0))]

        spec = dict(field["spec"])
        if spec.get("starts"):
            spec["starts"] = move(spec["starts"])
        connection.execute(
            fields.update().where(fields.c.id == field["id"]).values(
                spec=spec, bounds=flow.bounds.to_dict(), grid_shape=[int(flow.y.size), int(flow.x.size)],  # type: ignore[attr-defined]
                v_fm=max_flow_speed(flow), geo={"lon0": frame.lon0, "lat0": frame.lat0},
            )
        )  # fmt: skip
        for job in connection.execute(sa.select(jobs).where(jobs.c.field_id == field["id"])).mappings().all():
            values: dict[str, Any] = {"goal": move([job["goal"]])[0], "obstacles": [move(p) for p in job["obstacles"]]}
            learned = [job[key] for key in ("policy_blob_id", "curve_blob_id") if job[key] is not None]
            retrain = bool(learned) or job["status"] == "running"
            connection.execute(jobs.update().where(jobs.c.id == job["id"]).values(**values, **(RETRAIN if retrain else {})))
            if retrain:
                connection.execute(blobs.delete().where(blobs.c.id.in_([*learned, checkpoint_blob_id(job["id"])])))


def downgrade() -> None:
    """Not reversible: the old frame misplaced points on large boxes, and the policies are gone."""
    raise NotImplementedError("0004 re-expressed geographic fields in the conformal frame; restore a backup to go back")
