"""An ASGI middleware that refuses request bodies over a size limit with 413.

The body is read here, counted, and handed on whole, so a chunked request without a
Content-Length is held to the same limit as one that declares its size.
"""

from __future__ import annotations

import json

DEFAULT_MAX_BODY = 1 << 20  # 1 MiB: a full telemetry batch of 1000 poses is about 110 KiB


class BodySizeLimit:
    def __init__(self, app, max_body: int = DEFAULT_MAX_BODY):
        self.app = app
        self.max_body = max_body

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        declared = None
        for key, value in scope.get("headers", ()):
            if key == b"content-length":
                declared = value
        if declared is not None:
            if not declared.isdigit():
                return await self._refuse(send, 400, "Content-Length is not a number")
            if int(declared) > self.max_body:
                return await self._too_large(send)
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # a disconnect before the body ended
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body:
                return await self._too_large(send)
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body, delivered = b"".join(chunks), False

        async def replay():
            nonlocal delivered
            if not delivered:
                delivered = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()  # after the body: wait for the disconnect as usual

        return await self.app(scope, replay, send)

    async def _too_large(self, send):
        await self._refuse(send, 413, f"request body over the limit of {self.max_body} bytes")

    @staticmethod
    async def _refuse(send, status: int, detail: str):
        payload = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(payload)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": payload})
