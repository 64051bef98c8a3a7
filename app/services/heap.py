"""Hand freed heap memory back to the OS after heavy requests (issue 11: the API's RSS).

glibc gives each thread that contends for malloc an arena of its own (up to 8 per core) and keeps
what is freed there for reuse, so after 8 concurrent NetCDF imports and 4 fine planner builds the
API held about 250 MB that was free yet still mapped (mallinfo2 in the server: 256 MB free in the
arenas against 187 MB in use; tracemalloc: 75 MB of live Python allocations, most of it cached
planners and worlds). Two measures: fewer arenas (``limit_arenas`` at start-up: threads then reuse
each other's freed chunks), and ``trim`` once a request's large transient buffers are freed
(``malloc_trim`` returns the free pages of every arena). Elsewhere than glibc both do nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger("flowroute.heap")

M_ARENA_MAX = -8
"""mallopt parameter of glibc's malloc.h."""
ARENAS = 2
"""Arenas for the API process: the threadpool's few heavy requests share them."""


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        libc.malloc_trim.argtypes, libc.mallopt.argtypes = [ctypes.c_size_t], [ctypes.c_int, ctypes.c_int]
        return libc
    except (OSError, AttributeError, TypeError):  # not glibc (musl, macOS)
        return None


_LIBC = _libc()


def limit_arenas(arenas: int = ARENAS) -> bool:
    """Cap glibc's malloc arenas for threads started from now on (the env MALLOC_ARENA_MAX does it only at exec)."""
    done = _LIBC is not None and _LIBC.mallopt(M_ARENA_MAX, arenas) == 1
    log.info("malloc arenas capped at %d: %s", arenas, done)
    return done


def trim() -> None:
    """Return the free pages of every malloc arena to the OS: after an import or a planner build, whose
    transient buffers (decoded variables, regridding, the search's queues) have just been freed."""
    if _LIBC is not None:
        _LIBC.malloc_trim(0)
