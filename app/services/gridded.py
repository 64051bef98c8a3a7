"""Gridded fields from real data: a NetCDF upload, or a CMEMS snapshot fetched once.

Both compute the field's canonical spec before the slow part (importing the file, or
downloading), so a repeated request returns the stored field without either. CMEMS
snapshots are also indexed by the domain's cache key in ``cmems_snapshots``: a second field
cut from the same snapshot (a slightly different box on the same 1/12 degree cells, say)
reuses the stored bytes instead of calling the toolbox, on any API replica.

These functions block (import, download): the API calls them in its threadpool.
"""

from __future__ import annotations

from typing import Any, cast

from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.adapters.cmems import load_cmems_field
from app.adapters.cmems_errors import CREDENTIALS_INVALID, CREDENTIALS_MISSING, ServiceUnavailable
from app.domain.cmems import CmemsRequest
from app.domain.errors import InvalidInput
from app.domain.fields.base import FlowField
from app.services import heap
from app.services.fields import Created, find_field, store_field
from app.services.sources import CmemsSource, NetcdfSource, PreparedField, spec_hash
from app.settings import Settings
from app.storage.blobs import get_blob, put_blob
from app.storage.models import SnapshotRecord
from app.storage.unit_of_work import read, write

NETCDF_MEDIA_TYPE = "application/x-netcdf"
SERVICE_CREDENTIALS_HELP = (
    "for this service you may instead set FLOWROUTE_CMEMS_USERNAME and FLOWROUTE_CMEMS_PASSWORD, "
    "or FLOWROUTE_CMEMS_CREDENTIALS_FILE, in the API's environment"
)
NETCDF = NetcdfSource()
CMEMS = CmemsSource()


def create_upload_field(session: Session, settings: Settings, request: dict[str, Any], data: bytes) -> Created:
    """A field from an uploaded NetCDF file; the same bytes, box, time and depth give the same field."""
    if not data:
        raise InvalidInput("file", "the upload is empty; send the NetCDF file as the multipart part 'file'")
    spec = NETCDF.spec(request, data)
    with read(session):
        existing = find_field(session, spec_hash(spec))
    if existing is not None:
        return existing, False
    prepared = NETCDF.build(spec, data, settings.max_field_cells)
    heap.trim()  # the import's decoded variables and regridding buffers are free now
    return store_field(session, prepared, request)


def _snapshot_field(session: Session, settings: Settings, request: CmemsRequest, spec: dict[str, Any]) -> tuple[PreparedField, str]:
    """The prepared field and the blob id of its snapshot: from the index, or fetched and indexed now."""
    with read(session):
        snapshot = session.get(SnapshotRecord, request.cache_key)
        data = None if snapshot is None else get_blob(session, snapshot.blob_id)
    if snapshot is not None and data is not None:
        return PreparedField(CMEMS.name, spec, CMEMS.load(spec, data), data), snapshot.blob_id
    password = settings.cmems_password.get_secret_value() if settings.cmems_password else None
    try:
        imported, path = load_cmems_field(
            request,
            settings.cache_dir,
            settings.cmems_username,
            password,
            settings.cmems_credentials_file,
            settings.cmems_deadline_seconds,
            settings.max_field_cells,
        )
    except ServiceUnavailable as exc:
        if exc.code in (CREDENTIALS_MISSING, CREDENTIALS_INVALID):
            raise ServiceUnavailable(exc.code, f"{exc.message}; {SERVICE_CREDENTIALS_HELP}", exc.retry_after) from exc
        raise
    data = path.read_bytes()
    heap.trim()
    key = request.key_fields()
    with write(session):  # the snapshot is indexed on its own: a cache, whether or not its field is stored
        try:
            with session.begin_nested():
                blob_id = put_blob(session, "cmems", data, NETCDF_MEDIA_TYPE)
                session.add(
                    SnapshotRecord(
                        cache_key=request.cache_key,
                        dataset_id=key["dataset_id"],
                        dataset_version=key["dataset_version"],
                        bbox=key["bbox"],
                        time=key["time"],
                        depth=str(key["depth"]),
                        variables=key["variables"],
                        blob_id=blob_id,
                    )
                )
        except IntegrityError:
            # Another replica indexed the same snapshot meanwhile: use its blob (ours went with the savepoint).
            same = session.get(SnapshotRecord, request.cache_key)
            assert same is not None
            blob_id = same.blob_id
    return PreparedField(CMEMS.name, spec, cast(FlowField, imported.field), data), blob_id


def create_cmems_field(session: Session, settings: Settings, body: dict[str, Any]) -> Created:
    """A field cut from a CMEMS snapshot. Raises ``InvalidInput`` (422) or ``ServiceUnavailable`` (503/504)."""
    request = CMEMS.request(body)
    spec = CMEMS.spec(request)
    with read(session):
        existing = find_field(session, spec_hash(spec))
    if existing is not None:
        return existing, False
    prepared, blob_id = _snapshot_field(session, settings, request, spec)
    return store_field(session, prepared, body, data_blob_id=blob_id)
