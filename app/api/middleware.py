"""Request-size caps before routing: a JSON body over ``max_body_bytes`` or a multipart upload
over ``max_upload_bytes`` is answered 422 (in the validation shape, naming ``body`` or
``body.file``) without being read further, so a huge or endless body cannot fill memory."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import anyio.to_thread
import numpy as np
from numba import njit
from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodySizeLimit:
    """Pure ASGI middleware: checks ``Content-Length`` up front and counts streamed (chunked) bytes."""

    def __init__(self, app: ASGIApp, max_body_bytes: int, max_upload_bytes: int, multipart_paths: frozenset[str]) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.max_upload_bytes = max_upload_bytes
        self.multipart_paths = multipart_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        # The upload cap only where a route takes files: a multipart body elsewhere gets the JSON cap.
        upload = media_type(headers) == MULTIPART_TYPE and scope["path"].rstrip("/") in self.multipart_paths
        limit = self.max_upload_bytes if upload else self.max_body_bytes
        declared = headers.get("content-length", "")
        if declared.isdigit() and int(declared) > limit:
            await self._refuse(send, upload, limit, int(declared))
            return
        if declared.isdigit():
            await self.app(scope, receive, send)  # the server stops reading at the declared length
            return
        # No length given (chunked): read up to the cap, then replay what was read to the app.
        messages: list[Message] = []
        size = 0
        while True:
            message = await receive()
            messages.append(message)
            size += len(message.get("body", b""))
            if size > limit:
                await self._refuse(send, upload, limit, size)
                return
            if message["type"] != "http.request" or not message.get("more_body", False):
                break

        async def replay() -> Message:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)

    @staticmethod
    async def _refuse(send: Send, upload: bool, limit: int, size: int) -> None:
        setting = "FLOWROUTE_MAX_UPLOAD_BYTES" if upload else "FLOWROUTE_MAX_BODY_BYTES"
        what = "upload" if upload else "request body"
        detail: list[dict[str, Any]] = [
            {
                "loc": ["body", "file"] if upload else ["body"],
                "msg": f"the {what} is over {limit} bytes ({setting}); got {size}+",
                "type": "too_large",
            }
        ]
        payload = json.dumps({"detail": detail}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 422,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(payload)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": payload})


JSON_TYPES = ("application/json",)
MULTIPART_TYPE = "multipart/form-data"
MAX_JSON_DEPTH = 64
"""Deepest nesting of arrays and objects in a JSON body (a GeoJSON FeatureCollection needs 8)."""
OFF_LOOP_BYTES = 64 * 1024
"""A body at least this long is scanned in a worker thread: the event loop keeps answering (``/healthz``)."""


@njit(cache=True, nogil=True)
def _deepest(data: np.ndarray) -> int:  # pragma: no cover - compiled
    depth = deepest = 0
    inside = escaped = False
    for byte in data:
        if inside:
            if escaped:
                escaped = False
            elif byte == 92:  # backslash: the next byte is escaped
                escaped = True
            elif byte == 34:  # the closing quote
                inside = False
        elif byte == 34:
            inside = True
        elif byte == 91 or byte == 123:  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif byte == 93 or byte == 125:  # ] }
            depth -= 1
    return deepest


def json_depth(body: bytes) -> int:
    """Nesting depth of a JSON text, counted on the brackets outside strings.

    One pass, constant memory, compiled without the GIL: linear in the body's length whatever it
    holds (the regular expression it replaces was quadratic on a string of escaped quotes that
    never closes: 38 s for 78 KB, issue 18).
    """
    return int(_deepest(np.frombuffer(body, dtype=np.uint8))) if body else 0


def body_refusal(body: bytes) -> list[dict[str, Any]] | None:
    """The 422 detail for a JSON body with a NUL character or nested deeper than ``MAX_JSON_DEPTH``, else None."""
    if b"\\u0000" in body or b"\x00" in body:  # no database stores NUL in text (PostgreSQL refuses it)
        return [{"loc": ["body"], "msg": "the body contains a NUL character", "type": "nul_character"}]
    depth = json_depth(body)
    if depth > MAX_JSON_DEPTH:
        return [{"loc": ["body"], "msg": f"the JSON is nested {depth} deep; at most {MAX_JSON_DEPTH}", "type": "too_deep"}]
    return None


def media_type(headers: Mapping[str, str]) -> str:
    """The request's media type, lower case without parameters (RFC 9110: media types are case-insensitive)."""
    return headers.get("content-type", "").split(";")[0].strip().lower()


class BodyGuard:
    """Pure ASGI middleware for bodies of writes: ``application/json`` everywhere, ``multipart/form-data``
    only on the paths that take files, anything else 415; a JSON body nested deeper than
    ``MAX_JSON_DEPTH``, or a URL or JSON body with a NUL character, is answered 422 before any
    parser recurses into it or a database refuses it.

    A ``text/plain`` body is a "simple" request that a web page may send cross-origin without a
    preflight; refusing it keeps other sites from writing to a server without keys.
    """

    def __init__(self, app: ASGIApp, multipart_paths: frozenset[str]) -> None:
        self.app = app
        self.multipart_paths = multipart_paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        if "\x00" in scope["path"] or b"%00" in scope.get("query_string", b"") or b"\x00" in scope.get("query_string", b""):
            await _answer(send, 422, [{"loc": ["path"], "msg": "the URL contains a NUL character", "type": "nul_character"}])
            return
        if scope["method"] not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        media = media_type(headers)
        if media == MULTIPART_TYPE and scope["path"].rstrip("/") in self.multipart_paths:
            await self.app(scope, receive, send)
            return
        if media not in JSON_TYPES:
            if not media and headers.get("content-length", "0") == "0" and "transfer-encoding" not in headers:
                await self.app(scope, receive, send)  # no body at all: the route says what it needs
                return
            allowed = "application/json" + (f" or {MULTIPART_TYPE}" if scope["path"].rstrip("/") in self.multipart_paths else "")
            await _answer(send, 415, [{"loc": ["header", "content-type"], "msg": f"{media or 'none'} is not accepted; send {allowed}", "type": "unsupported_media_type"}])
            return
        messages: list[Message] = []
        chunks: list[bytes] = []
        while True:
            message = await receive()
            messages.append(message)
            chunks.append(message.get("body", b""))
            if message["type"] != "http.request" or not message.get("more_body", False):
                break
        body = b"".join(chunks)
        refusal = await anyio.to_thread.run_sync(body_refusal, body) if len(body) >= OFF_LOOP_BYTES else body_refusal(body)
        if refusal is not None:
            await _answer(send, 422, refusal)
            return

        async def replay() -> Message:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)


async def _answer(send: Send, status: int, detail: list[dict[str, Any]]) -> None:
    payload = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": payload})
