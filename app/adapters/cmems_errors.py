"""Errors of the CMEMS adapter that are about the service, not the user's input.

    FlowRouteError                     (app.domain.errors)
    ├── InvalidInput                   bbox / time / depth / dataset_id / variables unusable -> 422
    └── ServiceUnavailable             CMEMS cannot answer now; ``code`` says why -> 503 (504 for a timeout)

Kept apart from ``app.adapters.cmems`` so the HTTP layer can map them without importing the
``copernicusmarine`` toolbox (slow to import, and it reconfigures logging).
"""

from __future__ import annotations

from app.domain.errors import FlowRouteError

CREDENTIALS_HELP = (
    "set COPERNICUSMARINE_SERVICE_USERNAME and COPERNICUSMARINE_SERVICE_PASSWORD, or write the toolbox's "
    "credentials file with `copernicusmarine login` (~/.copernicusmarine/.copernicusmarine-credentials; "
    "its directory may be set with COPERNICUSMARINE_CREDENTIALS_DIRECTORY)"
)

CREDENTIALS_MISSING = "cmems_credentials_missing"
"""No username/password in the arguments, the environment or a credentials file."""
CREDENTIALS_INVALID = "cmems_credentials_invalid"
"""The authentication server rejected the username/password."""
UNREACHABLE = "cmems_unreachable"
"""The authentication server, catalogue or data store could not be reached (network, DNS, TLS)."""
TIMEOUT = "cmems_timeout"
"""The fetch did not finish within its deadline; nothing was cached."""
DATASET_UPDATING = "cmems_dataset_updating"
"""The dataset is being updated by CMEMS; retry later."""
FAILED = "cmems_failed"
"""The toolbox failed in an unexpected way; the message carries its error."""

CODES = (CREDENTIALS_MISSING, CREDENTIALS_INVALID, UNREACHABLE, TIMEOUT, DATASET_UPDATING, FAILED)


class ServiceUnavailable(FlowRouteError):
    """CMEMS cannot serve the request now: ``code`` (one of ``CODES``) and a ``message`` saying what to do.

    ``retry_after`` (s) is a hint for transient causes (unreachable, timeout, updating), None otherwise.
    """

    def __init__(self, code: str, message: str, retry_after: float | None = None) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.retry_after = retry_after
