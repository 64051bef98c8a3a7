"""Workers: claim jobs from the database queue, train on Ray, report progress, store results."""

import os

# Ray reads this when imported: without it, its C++ crash handler takes over SIGTERM and the
# process dies before uvicorn's (or the worker's) clean shutdown gives the jobs back.
os.environ.setdefault("RAY_DISABLE_FAILURE_SIGNAL_HANDLER", "1")
