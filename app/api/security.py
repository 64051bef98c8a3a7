"""Optional API keys for writes: with ``FLOWROUTE_API_KEYS`` set, every POST and DELETE needs
one of them in the ``X-API-Key`` header (401 without, 403 with a wrong one); reads stay open
so the viewer and dashboards need no secret."""

from __future__ import annotations

import hmac

from fastapi import HTTPException, Request, Security
from fastapi.security import APIKeyHeader

API_KEY_HEADER = "X-API-Key"
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})

_header = APIKeyHeader(name=API_KEY_HEADER, auto_error=False, description="Required for POST/DELETE when FLOWROUTE_API_KEYS is set.")


def require_api_key(request: Request, key: str | None = Security(_header)) -> None:
    """Let reads through; let writes through only with a configured key (compared in constant time)."""
    keys = request.app.state.settings.api_key_set
    if not keys or request.method not in WRITE_METHODS:
        return
    if not key:
        raise HTTPException(
            status_code=401,
            detail=f"this server requires an API key for writes: send it as {API_KEY_HEADER}",
            headers={"WWW-Authenticate": API_KEY_HEADER},
        )
    if not any(hmac.compare_digest(key.encode(), k.encode()) for k in keys):
        raise HTTPException(status_code=403, detail="the API key is not valid")
