"""The CMEMS adapter: fetch a request with ``copernicusmarine.open_dataset``, cache it as NetCDF, load it as a field.

Network, credentials and file locks live here, beside the services, not in the domain (which knows the
request, ``app.domain.cmems``, and how to read the file, ``app.domain.fields.netcdf``).

``fetch_cmems`` never prompts and never hangs: credentials are resolved here (arguments, the
toolbox's environment variables, its credentials file, ``~/.netrc``) and always passed
explicitly, so the toolbox's interactive prompt is unreachable; the toolbox's HTTP retries
are turned down before it is imported; and the whole call (authentication, catalogue, chunk
reads) runs in a daemon thread with a deadline. Offline it fails in well under a second with
``ServiceUnavailable("cmems_unreachable")``.

A file is validated (time within a step, region covered, some water, size cap) before it is
written atomically, so a key present on disk is complete and is never downloaded again. A window
keeps every snapshot from its snapped start to its snapped end.
"""

from __future__ import annotations

import base64
import configparser
import contextlib
import fcntl
import json
import netrc
import os
import tempfile
import threading
import time as clock
from collections.abc import Iterator
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from app.adapters.cmems_errors import (
    CREDENTIALS_HELP,
    CREDENTIALS_INVALID,
    CREDENTIALS_MISSING,
    DATASET_UPDATING,
    FAILED,
    TIMEOUT,
    UNREACHABLE,
    ServiceUnavailable,
)
from app.domain.cmems import GRID_ORIGIN, SURFACE_DEPTH, CmemsRequest, check_window_covered, time_tolerance
from app.domain.errors import FlowRouteError, InvalidInput
from app.domain.fields.hdf5 import hdf5_access
from app.domain.fields.netcdf import (
    DEFAULT_MAX_CELLS,
    FIELD_CAP_HINT,
    WINDOW_NODE_STEPS_PER_CELL,
    ImportedField,
    from_dataset,
    open_current_file,
)

DEFAULT_DEADLINE_S = 120.0
_CREDIT = "E.U. Copernicus Marine Service Information (CMEMS)"


def _credentials_file_values(path: Path) -> tuple[str | None, str | None]:
    """username/password from the toolbox's file (base64 of an ini with a [credentials] section)."""
    try:
        text = base64.standard_b64decode(path.read_bytes()).decode("utf8")
        config = configparser.RawConfigParser()
        config.read_string(text)
        return config.get("credentials", "username", fallback=None), config.get("credentials", "password", fallback=None)
    except (OSError, ValueError, configparser.Error) as exc:
        raise ServiceUnavailable(CREDENTIALS_MISSING, f"cannot read the credentials file {path} ({exc}); {CREDENTIALS_HELP}") from None


def resolve_credentials(username: str | None = None, password: str | None = None, credentials_file: Path | None = None) -> tuple[str, str]:
    """The CMEMS username/password, in the toolbox's order, or ``ServiceUnavailable`` saying what to set.

    Arguments, then ``COPERNICUSMARINE_SERVICE_USERNAME``/``_PASSWORD`` (read now, not at the
    toolbox's import), then ``credentials_file`` or the default credentials file, then
    ``~/.netrc`` (machine ``auth.marine.copernicus.eu``).
    """
    user = username or os.environ.get("COPERNICUSMARINE_SERVICE_USERNAME") or os.environ.get("COPERNICUS_MARINE_SERVICE_USERNAME")
    secret = password or os.environ.get("COPERNICUSMARINE_SERVICE_PASSWORD") or os.environ.get("COPERNICUS_MARINE_SERVICE_PASSWORD")
    if user and secret:
        return user, secret
    directory = Path(os.environ.get("COPERNICUSMARINE_CREDENTIALS_DIRECTORY") or Path.home() / ".copernicusmarine")
    file = Path(credentials_file) if credentials_file else directory / ".copernicusmarine-credentials"
    if credentials_file and not file.is_file():
        raise ServiceUnavailable(CREDENTIALS_MISSING, f"the credentials file {file} does not exist; {CREDENTIALS_HELP}")
    if file.is_file():
        file_user, file_secret = _credentials_file_values(file)
        user, secret = user or file_user, secret or file_secret
    netrc_path = Path.home() / ".netrc"
    if not (user and secret) and netrc_path.is_file():
        with contextlib.suppress(OSError, netrc.NetrcParseError):
            entry = netrc.netrc(str(netrc_path)).authenticators("auth.marine.copernicus.eu")
            if entry:
                user, secret = user or entry[0], secret or entry[2]
    if not (user and secret):
        raise ServiceUnavailable(CREDENTIALS_MISSING, f"CMEMS credentials are not configured: {CREDENTIALS_HELP}")
    return user, secret


def _toolbox() -> Any:
    """Import the toolbox with its HTTP retries and timeout turned down (they are read at import)."""
    os.environ.setdefault("COPERNICUSMARINE_HTTPS_RETRIES", "1")
    os.environ.setdefault("COPERNICUSMARINE_HTTPS_TIMEOUT", "10")
    import copernicusmarine

    return copernicusmarine


def _translate(exc: BaseException, toolbox: Any) -> FlowRouteError:
    """A toolbox / network exception as a typed domain error (see ``cmems_errors``)."""
    if isinstance(exc, FlowRouteError):
        return exc
    message = str(exc) or type(exc).__name__
    if isinstance(exc, toolbox.InvalidUsernameOrPassword):
        return ServiceUnavailable(CREDENTIALS_INVALID, f"CMEMS rejected the username/password ({message}); {CREDENTIALS_HELP}")
    if isinstance(exc, toolbox.CredentialsCannotBeNone):
        return ServiceUnavailable(CREDENTIALS_MISSING, f"CMEMS credentials are not configured: {CREDENTIALS_HELP}")
    if isinstance(exc, toolbox.DatasetUpdating):
        return ServiceUnavailable(DATASET_UPDATING, f"the dataset is being updated by CMEMS; retry later ({message})", retry_after=600)
    if isinstance(exc, (toolbox.DatasetNotFound, toolbox.ProductNotFound, KeyError)):
        return InvalidInput("dataset_id", f"not found in the CMEMS catalogue ({message})")
    if isinstance(exc, (toolbox.DatasetVersionNotFound, toolbox.DatasetVersionPartNotFound)):
        return InvalidInput("dataset_version", f"not found for this dataset ({message})")
    if isinstance(exc, toolbox.VariableDoesNotExistInTheDataset):
        return InvalidInput("variables", message)
    if isinstance(exc, toolbox.WrongDatetimeFormat):
        return InvalidInput("time", message)
    if isinstance(exc, toolbox.CoordinatesOutOfDatasetBounds):
        lowered = message.lower()
        field = "time" if "time" in lowered else "depth" if "depth" in lowered or "elevation" in lowered else "bbox"
        return InvalidInput(field, f"outside the dataset ({message})")
    network = type(exc).__module__.split(".")[0] in ("requests", "urllib3", "botocore", "aiohttp")
    if network or isinstance(exc, (toolbox.CouldNotConnectToAuthenticationSystem, OSError)):
        reason = f"the Copernicus Marine service could not be reached ({type(exc).__name__}: {message})"
        return ServiceUnavailable(UNREACHABLE, reason, retry_after=60)
    return ServiceUnavailable(FAILED, f"the copernicusmarine toolbox failed ({type(exc).__name__}: {message})")


def _with_deadline(work: Any, deadline_s: float, what: str) -> Any:
    """Run ``work()`` in a daemon thread; past ``deadline_s`` give up (the thread is abandoned)."""
    outcome: dict[str, Any] = {}

    def target() -> None:
        try:
            outcome["value"] = work()
        except BaseException as exc:  # handed back to the caller's thread below
            outcome["error"] = exc

    thread = threading.Thread(target=target, name=f"cmems-{what}", daemon=True)
    thread.start()
    thread.join(deadline_s)
    if thread.is_alive():
        raise ServiceUnavailable(TIMEOUT, f"the CMEMS fetch did not finish within {deadline_s:g} s; retry later", retry_after=60)
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("value")


@contextlib.contextmanager
def _key_lock(path: Path, deadline_s: float) -> Iterator[None]:
    """An exclusive lock per cache key across threads and processes: one download per key."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "a") as handle:
        give_up = clock.monotonic() + deadline_s
        while True:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if clock.monotonic() > give_up:
                    reason = "another fetch of the same snapshot is still running; retry later"
                    raise ServiceUnavailable(TIMEOUT, reason, retry_after=30) from None
                clock.sleep(0.05)
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _write_atomic(ds: xr.Dataset, path: Path) -> None:
    """Write NetCDF to a temporary file beside ``path``, fsync, then ``os.replace`` it in."""
    for var in ds.variables.values():
        var.encoding.clear()
    encoding: dict[str, dict[str, Any]] = {
        str(name): {"dtype": "float32", "_FillValue": np.float32(np.nan), "zlib": True, "complevel": 4} for name in ds.data_vars
    }
    if "time" in ds.coords:
        encoding["time"] = {"units": "hours since 1950-01-01", "calendar": "gregorian", "dtype": "float64"}
    fd, tmp = tempfile.mkstemp(prefix=path.stem, suffix=".nc.tmp", dir=path.parent)
    os.close(fd)
    try:
        with hdf5_access():
            ds.to_netcdf(tmp, engine="netcdf4", encoding=encoding)
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def fetch_cmems(
    request: CmemsRequest,
    cache_dir: Path,
    username: str | None = None,
    password: str | None = None,
    credentials_file: Path | None = None,
    deadline_s: float = DEFAULT_DEADLINE_S,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> Path:
    """The cached NetCDF of ``request``, downloading it once (see the module docstring).

    Raises ``InvalidInput`` (bbox, time, depth, dataset_id, dataset_version, variables) for a
    request CMEMS cannot serve, ``ServiceUnavailable`` when the service cannot be used now.
    """
    path = request.cache_path(cache_dir)
    if path.is_file():
        return path
    nodes = request.estimated_nodes()
    if nodes > max_cells:
        raise InvalidInput("bbox", f"the region has about {nodes} grid nodes over the limit of {max_cells}; {FIELD_CAP_HINT}")
    steps, cap = request.estimated_steps, WINDOW_NODE_STEPS_PER_CELL * max_cells
    if steps > 1 and nodes * steps > cap:
        reason = f"the window has {steps} time steps of about {nodes} grid nodes, over the limit of {cap} values; shorten the window or the box"
        raise InvalidInput("time_end", reason)
    if request.dataset_id.startswith("cmems_mod_glo_") and request.bbox.lat_min < GRID_ORIGIN[1]:
        raise InvalidInput("bbox", f"latitude {request.bbox.lat_min:g} is outside the dataset (it covers -80 .. 90)")
    user, secret = resolve_credentials(username, password, credentials_file)
    started = clock.monotonic()
    with _key_lock(path, deadline_s):
        if path.is_file():  # fetched by another worker while this one waited
            return path
        toolbox = _toolbox()
        box = request.snapped_bbox
        depth = SURFACE_DEPTH if request.depth is None else float(request.depth)
        when = request.fetch_time.replace(tzinfo=UTC)
        until = when if request.fetch_end is None else request.fetch_end.replace(tzinfo=UTC)

        def download() -> xr.Dataset | None:
            ds = toolbox.open_dataset(
                dataset_id=request.dataset_id,
                dataset_version=request.dataset_version,
                variables=list(request.variables),
                minimum_longitude=box.lon_min,
                maximum_longitude=box.lon_max,
                minimum_latitude=box.lat_min,
                maximum_latitude=box.lat_max,
                minimum_depth=depth,
                maximum_depth=depth,
                start_datetime=when,
                end_datetime=until,
                coordinates_selection_method="outside",
                username=user,
                password=secret,
            )
            return None if ds is None else ds.load()

        remaining = max(0.1, deadline_s - (clock.monotonic() - started))
        try:
            ds = _with_deadline(download, remaining, request.cache_key[:8])
        except (Exception, SystemExit) as exc:
            raise _translate(exc, toolbox) from exc
        if ds is None:  # the toolbox swallowed its own prompt's abort
            raise ServiceUnavailable(CREDENTIALS_MISSING, f"CMEMS credentials are not configured: {CREDENTIALS_HELP}")
        # Validate with the import pipeline before caching: time within a step, box covered, water, size.
        tolerance = time_tolerance(request.dataset_id)
        if request.time_end is None:
            from_dataset(ds, request.bbox, request.time, request.depth, max_cells, request.dataset_id, tolerance)
        else:
            checked = from_dataset(ds, request.bbox, request.fetch_time, request.depth, max_cells, request.dataset_id, tolerance, request.fetch_end)
            check_window_covered(request, checked.metadata.times, tolerance)
        ds.attrs.update(
            {
                "flowroute_dataset_id": request.dataset_id,
                "flowroute_dataset_version": request.dataset_version or "default",
                "flowroute_cache_key": request.cache_key,
                "flowroute_request": json.dumps(request.key_fields(), sort_keys=True),
                "flowroute_fetched_at": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                "credit": str(ds.attrs.get("credit", _CREDIT)),
            }
        )
        _write_atomic(ds, path)
    return path


def load_cmems_field(
    request: CmemsRequest,
    cache_dir: Path,
    username: str | None = None,
    password: str | None = None,
    credentials_file: Path | None = None,
    deadline_s: float = DEFAULT_DEADLINE_S,
    max_cells: int = DEFAULT_MAX_CELLS,
) -> tuple[ImportedField, Path]:
    """``fetch_cmems`` then import the cached file cut to the request's box: (field + metadata, path)."""
    path = fetch_cmems(request, cache_dir, username, password, credentials_file, deadline_s, max_cells)
    time = request.time if request.time_end is None else request.fetch_time
    imported = open_current_file(path, request.bbox, time, request.depth, max_cells, time_tolerance(request.dataset_id), request.fetch_end)
    meta = replace(imported.metadata, source=f"cmems:{request.dataset_id}")
    return ImportedField(imported.field, meta), path
