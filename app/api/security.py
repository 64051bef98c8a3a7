"""Optional API keys for writes: with ``FLOWROUTE_API_KEYS`` set, every POST, PUT, PATCH and DELETE
needs one of them in the ``X-API-Key`` header (401 without, 403 with a wrong one); reads stay
open so the viewer and dashboards need no secret.

``ApiKeyGate`` refuses on the headers alone, outermost, before any middleware reads or scans a
body: an anonymous client gets its 401 without costing the server its body (issue 18).
``require_api_key`` declares the key in the OpenAPI document and checks the same rule.
"""

from __future__ import annotations

import hmac
import json

from fastapi import HTTPException, Request, Security
from fastapi.security import APIKeyHeader
from starlette.types import ASGIApp, Receive, Scope, Send

API_KEY_HEADER = "X-API-Key"
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})
MISSING_KEY = f"this server requires an API key for writes: send it as {API_KEY_HEADER}"
WRONG_KEY = "the API key is not valid"

_header = APIKeyHeader(name=API_KEY_HEADER, auto_error=False, description="Required for POST/DELETE when FLOWROUTE_API_KEYS is set.")


def key_refusal(keys: frozenset[str], method: str, key: str | None) -> tuple[int, str] | None:
    """(status, message) when a request must be refused, None when it may go on (keys compared in constant time)."""
    if not keys or method not in WRITE_METHODS:
        return None
    if not key:
        return 401, MISSING_KEY
    if not any(hmac.compare_digest(key.encode(), k.encode()) for k in keys):
        return 403, WRONG_KEY
    return None


def require_api_key(request: Request, key: str | None = Security(_header)) -> None:
    """Let reads through; let writes through only with a configured key."""
    refusal = key_refusal(request.app.state.settings.api_key_set, request.method, key)
    if refusal is not None:
        status, message = refusal
        raise HTTPException(status_code=status, detail=message, headers={"WWW-Authenticate": API_KEY_HEADER} if status == 401 else None)


class ApiKeyGate:
    """Pure ASGI middleware: a write without a valid key is answered from its headers, its body unread."""

    def __init__(self, app: ASGIApp, keys: frozenset[str]) -> None:
        self.app = app
        self.keys = keys

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or not self.keys:
            await self.app(scope, receive, send)
            return
        wanted = API_KEY_HEADER.lower().encode()
        key = next((v.decode("latin-1") for k, v in scope["headers"] if k.lower() == wanted), None)
        refusal = key_refusal(self.keys, scope["method"], key)
        if refusal is None:
            await self.app(scope, receive, send)
            return
        status, message = refusal
        payload = json.dumps({"detail": message}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode()), (b"connection", b"close")]
        if status == 401:
            headers.append((b"www-authenticate", API_KEY_HEADER.encode()))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": payload})
