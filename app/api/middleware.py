"""Request-size caps before routing: a JSON body over ``max_body_bytes`` or a multipart upload
over ``max_upload_bytes`` is answered 422 (in the validation shape, naming ``body`` or
``body.file``) without being read further, so a huge or endless body cannot fill memory."""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send


class BodySizeLimit:
    """Pure ASGI middleware: checks ``Content-Length`` up front and counts streamed (chunked) bytes."""

    def __init__(self, app: ASGIApp, max_body_bytes: int, max_upload_bytes: int) -> None:
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.max_upload_bytes = max_upload_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}
        upload = headers.get("content-type", "").startswith("multipart/")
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
