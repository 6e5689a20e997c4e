"""Request limits of the service and the ASGI middleware that enforces the body size."""

from __future__ import annotations

import json
from dataclasses import dataclass

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from simview.images import MAX_IMAGE_PIXELS

#: Default largest request body (an uploaded image or observation archive), in bytes.
MAX_UPLOAD_BYTES = 20 * 1024 * 1024


@dataclass(frozen=True)
class Limits:
    """What one request may carry.

    Attributes:
        max_upload_bytes: largest request body (checked on ``Content-Length`` and while
            reading).
        max_image_pixels: largest ``width * height`` of an uploaded image (checked on the
            header by :func:`simview.images.open_rgb`, before decoding).
        max_extract_bytes: largest total size of an uploaded archive's extracted files.
        max_archive_members: most members in an uploaded archive.
        max_top_k: largest ``top_k`` of a query.
    """

    max_upload_bytes: int = MAX_UPLOAD_BYTES
    max_image_pixels: int = MAX_IMAGE_PIXELS
    max_extract_bytes: int = 10 * MAX_UPLOAD_BYTES
    max_archive_members: int = 20000
    max_top_k: int = 100


class BodyLimit:
    """ASGI middleware answering 413 to a request body over ``limit`` bytes.

    A declared ``Content-Length`` over the limit is refused before anything is read; a body
    without one (chunked) is counted while it arrives and refused once it passes the limit.
    """

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Pass the request on with its body read, or answer 413."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for key, value in scope.get("headers", []):
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    await _error(send, 400, "Content-Length is not a number")
                    return
                if declared > self.limit:
                    await _error(send, 413, self._message(declared))
                    return
        # Read the whole (bounded) body first, then replay it to the app.
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body = message.get("body", b"")
            size += len(body)
            if size > self.limit:
                await _error(send, 413, self._message(size))
                return
            chunks.append(body)
            more = message.get("more_body", False)
        data = b"".join(chunks)
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": data, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    def _message(self, size: int) -> str:
        mb = self.limit / (1024 * 1024)
        return f"request body of {size} bytes is over the limit of {self.limit} bytes ({mb:g} MB)"


async def _error(send: Send, status: int, message: str) -> None:
    body = json.dumps({"error": message}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
