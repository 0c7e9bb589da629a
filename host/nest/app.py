"""The nest's HTTP/JSON API, its live stream and its dashboard (FastAPI on uvicorn).

FastAPI because it validates every body against a declared model (clear 422s) and publishes
the OpenAPI schema of exactly what it validates, which is the robot app's contract; uvicorn is
its standard server. All writes go through one group-committing writer thread
(host.nest.writer); reads use per-thread connections (WAL lets them run beside the writer).

The routes live in host.nest.routes, one APIRouter per kind of business, and say who may call
them with host.nest.access's dependencies; this module builds the app around them.
"""

from __future__ import annotations

import sqlite3
import threading
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Callable

from fastapi import FastAPI
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from harvester_common import __version__

from . import arrival, db, principals
from .errors import NestError, unavailable
from .fastpath import TelemetryFastPath
from .limits import DEFAULT_MAX_BODY, BodySizeLimit
from .principals import Principal
from .routes import ROUTERS
from .routes.dashboard import STATIC
from .writer import Writer

REVOCATION_CHECK_SECONDS = 1.0  # a revoked token stops working within this time


class Nest:
    """What the app's handlers share: the writer, read connections, the clock, the token cache."""

    def __init__(self, path: Path, clock: Callable[[], float], sync: str = "full"):
        self.path = Path(path)
        self.clock = clock
        self.writer = Writer(self.path, sync=sync)  # creates and migrates the database first
        self._local = threading.local()
        self._tokens: dict[str, Principal] = {}  # token hash → principal
        self._revocation_mark = None
        self._next_revocation_check = 0.0
        self.streams: dict[str, int] = {}  # open event streams per token holder
        self.closing = False  # set as the server stops: open event streams end at their next update

    def reader(self):
        conn = getattr(self._local, "conn", None)
        if conn is None:
            conn = self._local.conn = db.connect(self.path)
        return conn

    async def read(self, fn):
        """Runs fn(conn, now) in one read transaction on a worker thread (a consistent snapshot)."""
        def job():
            conn = self.reader()
            conn.execute("BEGIN")
            try:
                return fn(conn, self.clock())
            finally:
                conn.execute("COMMIT")
        return await run_in_threadpool(job)

    async def write(self, fn):
        """Runs fn(conn, now) in the writer; returns once it is committed (or raises its refusal)."""
        return await self.writer.run(lambda conn: fn(conn, self.clock()))

    def cached_principal(self, token: str) -> Principal | None:
        """The token's principal if it is in the cache (no database access)."""
        self._check_revocations()
        return self._tokens.get(principals.token_hash(token))

    async def principal(self, token: str) -> Principal | None:
        hit = self.cached_principal(token)
        if hit is not None:
            return hit
        found = await run_in_threadpool(lambda: principals.lookup(self.reader(), token))
        if found is not None:
            self._tokens[principals.token_hash(token)] = found
        return found

    def _check_revocations(self) -> None:
        """Empties the token cache when a token was revoked (by the CLI, say): checked at most
        every REVOCATION_CHECK_SECONDS with one tiny indexed query."""
        now = time.monotonic()
        if now < self._next_revocation_check:
            return
        self._next_revocation_check = now + REVOCATION_CHECK_SECONDS
        mark = principals.revocation_mark(self.reader())
        if mark != self._revocation_mark:
            self._revocation_mark = mark
            self._tokens.clear()


def _printable(value):
    if isinstance(value, int):
        return value
    return str(value).encode("utf-8", "backslashreplace").decode("utf-8")


def create_app(db_path: Path | str, *, open_view: bool = False, max_body: int = DEFAULT_MAX_BODY,
               clock: Callable[[], float] = time.time, sync: str = "full") -> "NestApp":
    """The nest's app on the database at db_path. open_view: viewers' routes need no token.
    max_body: the largest request body in bytes. clock: the time the runs are kept in. sync: the
    writer's commits (host.nest.db.connect: "full", fsynced; "normal" for a virtual trial's nest)."""
    @asynccontextmanager
    async def lifespan(app):
        app.state.nest = Nest(Path(db_path), clock, sync)
        try:
            yield
        finally:
            app.state.nest.writer.close()

    app = FastAPI(title="harvester nest", version=__version__, lifespan=lifespan,
                  description="The swarm's shared state at the nest: pheromone waypoints, tags "
                              "read once, telemetry. See host/nest/README.md.")
    app.state.open_view = open_view  # read by access.viewer
    app.add_exception_handler(NestError, nest_error)
    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(sqlite3.Error, database_error)
    for router in ROUTERS:
        app.include_router(router)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return NestApp(app, max_body)


async def nest_error(request, exc: NestError):
    headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
    return JSONResponse(exc.body(), status_code=exc.status, headers=headers)


async def invalid_request(request, exc: RequestValidationError):
    # FastAPI's own reply echoes the input, and an input of NaN or a lone surrogate cannot
    # be written as JSON (that was a 500): name the field and say why, nothing more.
    return JSONResponse({"detail": [{"type": str(e.get("type", "")),
                                     "loc": [_printable(x) for x in e.get("loc", ())],
                                     "msg": _printable(e.get("msg", ""))} for e in exc.errors()]},
                        status_code=422)


async def database_error(request, exc: sqlite3.Error):
    refusal = unavailable(exc)
    return JSONResponse(refusal.body(), status_code=refusal.status)


class NestApp:
    """What is served: the body size limit and the telemetry fast path, in front of the
    FastAPI app (outside its middleware stack, which is most of a small request's cost)."""

    def __init__(self, api: FastAPI, max_body: int):
        self.api = api
        self._asgi = BodySizeLimit(TelemetryFastPath(api, api), max_body=max_body)

    async def __call__(self, scope, receive, send):
        nest = getattr(self.api.state, "nest", None)
        if scope["type"] == "http" and nest is not None:
            arrival.stamp(scope, nest.clock())
        await self._asgi(scope, receive, send)

    @property
    def state(self):
        return self.api.state

    def openapi(self) -> dict:
        return self.api.openapi()
