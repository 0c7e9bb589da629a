"""The nest's HTTP/JSON API, its live stream and its dashboard (FastAPI on uvicorn).

FastAPI because it validates every body against a declared model (clear 422s) and publishes
the OpenAPI schema of exactly what it validates, which is the robot app's contract; uvicorn is
its standard server. All writes go through one group-committing writer thread
(host.nest.writer); reads use per-thread connections (WAL lets them run beside the writer).
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
import threading
import time
import weakref
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Callable

from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from starlette.concurrency import run_in_threadpool

from sim import __version__

from . import db, principals, store
from .errors import NestError, unavailable
from .fastpath import TelemetryFastPath
from .limits import DEFAULT_MAX_BODY, BodySizeLimit
from .models import (Claim, ClaimAnswer, ClaimRefusal, Empty, Error, Health, NewPheromone,
                     NewPrincipal, NewRun, NewToken, PheromoneChoice, PheromoneList, PrincipalInfo,
                     RunInfo, RunState, Telemetry, TelemetryAnswer, Waypoint, WhoAmI)
from .principals import Principal
from .writer import Writer

STATIC = Path(__file__).with_name("static")
API = "/api/v1"
REVOCATION_CHECK_SECONDS = 1.0  # a revoked token stops working within this time
STREAM_PERIOD = 0.5  # seconds between dashboard updates (one run tick)
STREAMS_PER_TOKEN = 8  # open event streams per token (or per address with --open-view)
# The dashboard loads its script and style from here and talks only to this server.
CONTENT_SECURITY_POLICY = ("default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
                           "connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'")
RunName = str


class Nest:
    """What the app's handlers share: the writer, read connections, the clock, the token cache."""

    def __init__(self, path: Path, clock: Callable[[], float]):
        self.path = Path(path)
        self.clock = clock
        self.writer = Writer(self.path)  # creates and migrates the database first
        self._local = threading.local()
        self._tokens: dict[str, Principal] = {}  # token hash → principal
        self._revocation_mark = None
        self._next_revocation_check = 0.0
        self.streams: dict[str, int] = {}  # open event streams per token holder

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


def refusals(*codes: int) -> dict:
    """The OpenAPI description of a route's refusals."""
    text = {401: "no valid token", 403: "this token may not do this", 404: "no such run",
            409: "conflict (see the detail)", 413: "body too large", 422: "invalid input",
            429: "too many event streams open with this token"}
    return {c: {"model": Error, "description": text[c]} for c in codes if c != 422}


bearer = HTTPBearer(auto_error=False, description="a robot's, operator's or viewer's token")


def create_app(db_path: Path | str, *, open_view: bool = False, max_body: int = DEFAULT_MAX_BODY,
               clock: Callable[[], float] = time.time) -> "NestApp":
    @asynccontextmanager
    async def lifespan(app):
        app.state.nest = Nest(Path(db_path), clock)
        try:
            yield
        finally:
            app.state.nest.writer.close()

    app = FastAPI(title="harvester nest", version=__version__, lifespan=lifespan,
                  description="The swarm's shared state at the nest: pheromone waypoints, tags "
                              "read once, telemetry. See host/nest/README.md.")

    @app.exception_handler(NestError)
    async def nest_error(request, exc: NestError):
        headers = {"WWW-Authenticate": "Bearer"} if exc.status == 401 else None
        return JSONResponse(exc.body(), status_code=exc.status, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def invalid_request(request, exc: RequestValidationError):
        # FastAPI's own reply echoes the input, and an input of NaN or a lone surrogate cannot
        # be written as JSON (that was a 500): name the field and say why, nothing more.
        return JSONResponse({"detail": [{"type": str(e.get("type", "")),
                                         "loc": [_printable(x) for x in e.get("loc", ())],
                                         "msg": _printable(e.get("msg", ""))} for e in exc.errors()]},
                            status_code=422)

    @app.exception_handler(sqlite3.Error)
    async def database_error(request, exc: sqlite3.Error):
        refusal = unavailable(exc)
        return JSONResponse(refusal.body(), status_code=refusal.status)

    def nest(request: Request) -> Nest:
        return request.app.state.nest

    async def authenticated(request: Request,
                            cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Principal:
        if cred is None:
            raise NestError(401, "a bearer token is required (Authorization: Bearer TOKEN)")
        found = await nest(request).principal(cred.credentials)
        if found is None:
            raise NestError(401, "unknown or revoked token")
        return found

    async def operator(who: Principal = Depends(authenticated)) -> Principal:
        if who.role != "operator":
            raise NestError(403, f"{who.name} is a {who.role}: this needs an operator token")
        return who

    async def viewer(request: Request,
                     cred: HTTPAuthorizationCredentials | None = Depends(bearer)) -> Principal | None:
        if open_view:
            return None
        who = await authenticated(request, cred)
        if who.role not in ("viewer", "operator"):
            raise NestError(403, f"{who.name} is a {who.role}: this needs a viewer token")
        return who

    async def robot_self(robot: str, who: Principal = Depends(authenticated)) -> Principal:
        if who.role != "robot":
            raise NestError(403, f"{who.name} is a {who.role}: only robots write here")
        if who.name != robot:
            raise NestError(403, f"robot {who.name} cannot write as robot {robot}")
        return who

    # ---- health and identity ----

    @app.get(API + "/health", tags=["meta"], response_model=Health)
    async def health(request: Request):
        version = await nest(request).read(lambda conn, now: db.schema_version(conn))
        return {"status": "ok", "version": __version__, "schema_version": version}

    @app.get(API + "/whoami", tags=["meta"], response_model=WhoAmI, responses=refusals(401))
    async def whoami(who: Principal = Depends(authenticated)):
        return {"name": who.name, "role": who.role}

    # ---- principals ----

    @app.post(API + "/robots", status_code=201, tags=["operator"], response_model=NewToken,
              responses=refusals(401, 403, 409, 413))
    async def add_robot(body: NewPrincipal, request: Request, who: Principal = Depends(operator)):
        def add(conn, now):
            try:
                return principals.add(conn, body.name, "robot")
            except principals.UserError as exc:
                raise NestError(409, str(exc)) from None
        token = await nest(request).write(add)
        return {"name": body.name, "role": "robot", "token": token}

    @app.get(API + "/robots", tags=["viewer"], response_model=list[PrincipalInfo],
             responses=refusals(401, 403))
    async def list_robots(request: Request, who=Depends(viewer)):
        rows = await nest(request).read(lambda conn, now: principals.listing(conn, "robot"))
        return [{k: r[k] for k in ("name", "role", "created_at")} for r in rows if not r["revoked_at"]]

    # ---- runs ----

    @app.post(API + "/runs", status_code=201, tags=["operator"], response_model=RunInfo,
              responses=refusals(401, 403, 409, 413))
    async def start_run(body: NewRun, request: Request, who: Principal = Depends(operator)):
        fields = body.model_dump()

        def start(conn, now):
            return store.start_run(conn, now, started_by=who.name, **fields).to_json(now)
        return await nest(request).write(start)

    @app.get(API + "/runs", tags=["viewer"], response_model=list[RunInfo], responses=refusals(401, 403))
    async def list_runs(request: Request, who=Depends(viewer)):
        return await nest(request).read(
            lambda conn, now: [r.to_json(now) for r in store.list_runs(conn)])

    @app.get(API + "/runs/current", tags=["robot"], response_model=RunInfo, responses=refusals(401, 404))
    async def current_run(request: Request, who: Principal = Depends(authenticated)):
        def current(conn, now):
            run = store.current_run(conn)
            if run is None:
                raise NestError(404, "no run is active")
            return run.to_json(now)
        return await nest(request).read(current)

    @app.get(API + "/runs/{run}", tags=["robot"], response_model=RunInfo, responses=refusals(401, 404))
    async def get_run(run: RunName, request: Request, who: Principal = Depends(authenticated)):
        return await nest(request).read(lambda conn, now: store.get_run(conn, run).to_json(now))

    @app.post(API + "/runs/{run}/stop", tags=["operator"], response_model=RunInfo,
              responses=refusals(401, 403, 404, 409))
    async def stop_run(run: RunName, request: Request, who: Principal = Depends(operator)):
        return await nest(request).write(lambda conn, now: store.stop_run(conn, now, run).to_json(now))

    # ---- robots' writes ----

    @app.post(API + "/runs/{run}/robots/{robot}/claims", tags=["robot"], response_model=ClaimAnswer,
              responses={**refusals(401, 403, 404, 413),
                         409: {"model": ClaimRefusal, "description": "the tag was already read (or the "
                               "run is stopped, or the request id was used for another tag)"}})
    async def claim(run: RunName, robot: str, body: Claim, request: Request,
                    who: Principal = Depends(robot_self)):
        status, answer = await nest(request).write(
            lambda conn, now: store.claim_tag(conn, now, run, robot, body.tag, body.request_id,
                                              body.x, body.y))
        return JSONResponse(answer, status_code=status)

    @app.post(API + "/runs/{run}/robots/{robot}/pheromones", status_code=201, tags=["robot"],
              response_model=Waypoint, responses=refusals(401, 403, 404, 409, 413))
    async def lay_pheromone(run: RunName, robot: str, body: NewPheromone, request: Request,
                            who: Principal = Depends(robot_self)):
        return await nest(request).write(
            lambda conn, now: store.lay_pheromone(conn, now, run, robot, body.x, body.y, body.count,
                                                  body.request_id))

    @app.post(API + "/runs/{run}/robots/{robot}/pheromone-choice", tags=["robot"],
              response_model=PheromoneChoice, responses=refusals(401, 403, 404, 409))
    async def pheromone_choice(run: RunName, robot: str, request: Request, body: Empty | None = None,
                               who: Principal = Depends(robot_self)):
        return await nest(request).write(
            lambda conn, now: store.choose_pheromone(conn, now, run, robot))

    @app.post(API + "/runs/{run}/robots/{robot}/telemetry", tags=["robot"], response_model=TelemetryAnswer,
              responses=refusals(401, 403, 404, 409, 413))
    async def telemetry(run: RunName, robot: str, body: Telemetry, request: Request,
                        who: Principal = Depends(robot_self)):
        poses = [p.model_dump() for p in body.poses]
        events = [e.model_dump() for e in body.events]
        return await nest(request).write(
            lambda conn, now: store.add_telemetry(conn, now, run, robot, poses, events))

    # ---- views ----

    @app.get(API + "/runs/{run}/pheromones", tags=["viewer"], response_model=PheromoneList,
             responses=refusals(401, 403, 404))
    async def pheromones(run: RunName, request: Request, who=Depends(viewer)):
        return await nest(request).read(lambda conn, now: store.list_pheromones(conn, now, run))

    @app.get(API + "/runs/{run}/state", tags=["viewer"], response_model=RunState,
             responses=refusals(401, 403, 404))
    async def state(run: RunName, request: Request, who=Depends(viewer),
                    track: int = Query(200, ge=0, le=5000)):
        return await nest(request).read(lambda conn, now: store.run_state(conn, now, run, track))

    @app.get(API + "/runs/{run}/stream", tags=["viewer"],
             response_class=StreamingResponse,
             responses={200: {"content": {"text/event-stream": {}},
                              "description": "server-sent `update` events"},
                        **refusals(401, 403, 404, 429)})
    async def stream(run: RunName, request: Request, who=Depends(viewer),
                     after_pose: int = Query(0, ge=0, le=2**62), after_claim: int = Query(0, ge=0, le=2**62)):
        the_nest = nest(request)
        await the_nest.read(lambda conn, now: store.get_run(conn, run))  # 404 before streaming
        holder = f"{who.role}:{who.name}" if who is not None else f"address:{request.client.host if request.client else '?'}"
        if the_nest.streams.get(holder, 0) >= STREAMS_PER_TOKEN:
            raise NestError(429, f"{STREAMS_PER_TOKEN} event streams are already open with this token: "
                                 "close one first")
        the_nest.streams[holder] = the_nest.streams.get(holder, 0) + 1
        released = False

        def release():  # once, when the stream ends or is dropped before it began
            nonlocal released
            if not released:
                released = True
                the_nest.streams[holder] -= 1
                if not the_nest.streams[holder]:
                    del the_nest.streams[holder]

        def changes(conn, now, cursor):
            r = store.get_run(conn, run)
            tick = r.tick(now)
            poses = store.poses_since(conn, r, cursor["pose"])
            claims = store.claims_since(conn, r, cursor["claim"])
            live = [store.waypoint_json(w, r, tick, s) for w, s in store.live_pheromones(conn, r, tick)]
            return r.to_json(now), tick, poses, claims, live, store.pheromones_laid(conn, r)

        async def events():
            try:
                async for chunk in updates():
                    yield chunk
            finally:
                release()

        async def updates():
            cursor = {"pose": after_pose, "claim": after_claim}
            last_pheromones, last_status, last_laid, quiet = None, None, None, 0
            yield "retry: 2000\n\n"
            while True:
                run_json, tick, poses, claims, live, laid = await the_nest.read(
                    lambda conn, now: changes(conn, now, cursor))
                if poses:
                    cursor["pose"] = poses[-1]["id"]
                if claims:
                    cursor["claim"] = claims[-1]["id"]
                ids = [w["id"] for w in live]
                if poses or claims or ids != last_pheromones or laid != last_laid or run_json["status"] != last_status \
                        or (live and quiet >= 4):
                    latest = {}
                    for p in poses:  # the dashboard wants where each robot is, and its path
                        latest.setdefault(p["robot"], []).append(p)
                    update = {"tick": round(tick, 4), "run": run_json, "claims": claims,
                              "pheromones": live, "laid": laid,
                              "poses": [p for group in latest.values() for p in group[-50:]]}
                    yield f"event: update\ndata: {json.dumps(update)}\n\n"
                    last_pheromones, last_status, last_laid, quiet = ids, run_json["status"], laid, 0
                else:
                    quiet += 1
                    if quiet % 20 == 0:
                        yield ": keep-alive\n\n"
                await asyncio.sleep(STREAM_PERIOD)

        body = events()
        weakref.finalize(body, release)
        return StreamingResponse(body, media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})

    # ---- dashboard ----

    @app.get("/", include_in_schema=False)
    async def root():
        return RedirectResponse("/dashboard")

    @app.get("/dashboard", include_in_schema=False)
    async def dashboard():
        # The page holds no data: it asks the API with the token from its URL's #fragment.
        return FileResponse(STATIC / "dashboard.html", headers={"Cache-Control": "no-store",
                                                                 "Content-Security-Policy": CONTENT_SECURITY_POLICY,
                                                                 "X-Content-Type-Options": "nosniff"})

    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return NestApp(app, max_body)


class NestApp:
    """What is served: the body size limit and the telemetry fast path, in front of the
    FastAPI app (outside its middleware stack, which is most of a small request's cost)."""

    def __init__(self, api: FastAPI, max_body: int):
        self.api = api
        self._asgi = BodySizeLimit(TelemetryFastPath(api, api), max_body=max_body)

    async def __call__(self, scope, receive, send):
        await self._asgi(scope, receive, send)

    @property
    def state(self):
        return self.api.state

    def openapi(self) -> dict:
        return self.api.openapi()
