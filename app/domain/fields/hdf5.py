"""The one guarded place for NetCDF/HDF5 access in a process.

The HDF5 C library keeps global state and the netCDF4 wheels are not built thread-safe: two
threads inside it at once (even on different files) corrupt memory and kill the process
(Unidata/netcdf4-python #844; on this service, four concurrent netCDF-4 uploads killed
``serve``). So every open, read, write and close of a NetCDF file, from bytes or from a path,
runs under ``hdf5_access()``: one re-entrant lock for the whole process, taken outside
xarray's own per-operation ``HDF5_LOCK`` (always in that order, so they cannot deadlock).
Imports are short (the cell caps bound them), so serialising them costs little.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

_LOCK = threading.RLock()


@contextmanager
def hdf5_access() -> Iterator[None]:
    """Hold the process-wide NetCDF/HDF5 lock (re-entrant: nested guarded calls are fine)."""
    with _LOCK:
        yield
