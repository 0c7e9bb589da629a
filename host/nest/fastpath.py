"""The API's hot path, POST …/robots/{robot}/telemetry, without the framework's per-request
machinery.

768 robots posting at 2 Hz is 1,536 requests a second, and on a small nest computer most of a
request's CPU goes to routing and dependency solving, not to the work. This middleware answers
only the common case (the robot's own token, by the routes' own check
access.robot_self_refusal; a body that the same pydantic model accepts) and hands everything else to the FastAPI route, which gives the documented answers
and stays the OpenAPI description. Both call the same store.add_telemetry.
"""

from __future__ import annotations

import json
import re
import sqlite3

from pydantic import ValidationError

from . import arrival, store
from .access import API, robot_self_refusal
from .errors import NestError, unavailable
from .models import Telemetry

PATH = re.compile("^" + re.escape(API) + r"/runs/([A-Za-z0-9_.-]{1,64})/robots/([A-Za-z0-9_.-]{1,64})/telemetry$")


class TelemetryFastPath:
    def __init__(self, app, fastapi_app):
        self.app = app
        self.fastapi_app = fastapi_app

    async def __call__(self, scope, receive, send):
        match = None
        if scope["type"] == "http" and scope["method"] == "POST":
            match = PATH.fullmatch(scope["path"])
        if match is None:
            return await self.app(scope, receive, send)
        nest = self.fastapi_app.state.nest
        principal = None
        for key, value in scope["headers"]:
            if key == b"authorization" and value[:7].lower() == b"bearer ":
                token = value[7:].strip().decode("latin-1")
                principal = nest.cached_principal(token) or await nest.principal(token)
        body = await read_body(receive)
        if robot_self_refusal(principal, match[2]) is None:  # else the route refuses, as documented
            try:
                batch = Telemetry.model_validate_json(body)
            except ValidationError:
                batch = None
            if batch is not None:
                run, robot, came = match[1], match[2], arrival.arrived(scope)
                poses = [p.model_dump() for p in batch.poses]
                events = [e.model_dump() for e in batch.events]
                try:
                    answer = await nest.write(
                        lambda conn, now: store.add_telemetry(conn, now, run, robot, poses, events, came))
                    status = 200
                except NestError as exc:
                    answer, status = exc.body(), exc.status
                except sqlite3.Error as exc:
                    refusal = unavailable(exc)
                    answer, status = refusal.body(), refusal.status
                return await send_json(send, status, answer)
        # Anything unusual: the framework's route, with the body it has not seen yet.
        delivered = False

        async def replay():
            nonlocal delivered
            if not delivered:
                delivered = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return await self.app(scope, replay, send)


async def read_body(receive) -> bytes:
    chunks = []
    while True:
        message = await receive()
        if message["type"] != "http.request":
            break
        chunks.append(message.get("body", b""))
        if not message.get("more_body", False):
            break
    return b"".join(chunks)


async def send_json(send, status: int, obj) -> None:
    payload = json.dumps(obj).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"),
                            (b"content-length", str(len(payload)).encode())]})
    await send({"type": "http.response.body", "body": payload})
