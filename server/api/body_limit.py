"""Refuse request bodies over the upload cap before they are read, spooled or parsed.

Starlette spools multipart files to disk before a route sees them, so a route-level size check
alone would let anyone fill the disk. This ASGI middleware answers 413 (problem+json,
``upload_too_large``) as soon as the declared ``Content-Length`` or the bytes actually received
exceed the cap (chunked bodies have no declared length). A response sent before the request's
body was read (a refused token, too many uploads) closes the connection.
"""

from __future__ import annotations

import json
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.api.problems import PROBLEM_MEDIA_TYPE

#: multipart boundaries and headers on top of the file itself
OVERHEAD = 64 * 1024


class BodySizeLimit:
    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes + OVERHEAD

    async def _reject(self, send: Send) -> None:
        body = json.dumps(
            {
                "type": "/problems/upload_too_large",
                "title": "Content Too Large",
                "status": 413,
                "detail": f"the request body exceeds {self.max_bytes} bytes",
                "code": "upload_too_large",
                "max_bytes": self.max_bytes,
            }
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", PROBLEM_MEDIA_TYPE.encode()),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] not in ("POST", "PUT", "PATCH"):
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        declared = headers.get(b"content-length")
        if declared is not None and declared.isdigit() and int(declared) > self.max_bytes:
            await self._reject(send)
            return
        received = 0
        exceeded = False
        replaced = False
        body_read = not (declared not in (None, b"0") or b"transfer-encoding" in headers)

        async def limited_receive() -> Message:
            nonlocal received, exceeded, body_read
            if exceeded:
                return {"type": "http.disconnect"}
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if not message.get("more_body", False):
                    body_read = True
                if received > self.max_bytes:
                    exceeded = True  # stop reading: the body parser sees a disconnect
                    return {"type": "http.disconnect"}
            return message

        async def guarded_send(message: Message) -> None:
            nonlocal replaced
            if not exceeded:
                if message["type"] == "http.response.start" and not body_read:
                    # refused before its body was read (a bad token, too many uploads): end
                    # the connection instead of receiving the rest of the body for nothing
                    message = {
                        **message,
                        "headers": [*message.get("headers", []), (b"connection", b"close")],
                    }
                await send(message)
            elif message["type"] == "http.response.start" and not replaced:
                replaced = True  # whatever the app made of the cut body, the answer is 413
                await self._reject(send)

        try:
            await self.app(scope, limited_receive, guarded_send)
        except Exception:
            if not exceeded:
                raise
        if exceeded and not replaced:
            await self._reject(send)

    def __repr__(self) -> str:  # pragma: no cover - debugging aid
        return f"BodySizeLimit(max_bytes={self.max_bytes})"


def install(app: Any, max_bytes: int) -> None:
    app.add_middleware(BodySizeLimit, max_bytes=max_bytes)
