"""What viewers (and the dashboard) read: a run's pheromones, its state, its live stream."""

from __future__ import annotations

import asyncio
import json
import weakref

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import StreamingResponse

from harvester_common.units import TICK_S

from .. import store
from ..access import API, nest, refusals, viewer
from ..errors import NestError
from ..models import PheromoneList, RunState
from .runs import RunName

router = APIRouter(prefix=API)
STREAM_PERIOD = TICK_S  # seconds between dashboard updates (one run tick)
STREAMS_PER_TOKEN = 8  # open event streams per token (or per address with --open-view)


@router.get("/runs/{run}/pheromones", tags=["viewer"], response_model=PheromoneList,
            responses=refusals(401, 403, 404))
async def pheromones(run: RunName, request: Request, who=Depends(viewer)):
    return await nest(request).read(lambda conn, now: store.list_pheromones(conn, now, run))


@router.get("/runs/{run}/state", tags=["viewer"], response_model=RunState,
            responses=refusals(401, 403, 404))
async def state(run: RunName, request: Request, who=Depends(viewer),
                track: int = Query(200, ge=0, le=5000)):
    return await nest(request).read(lambda conn, now: store.run_state(conn, now, run, track))


@router.get("/runs/{run}/stream", tags=["viewer"],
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

    async def events():
        try:
            async for chunk in updates(the_nest, run, after_pose, after_claim):
                yield chunk
        finally:
            release()

    body = events()
    weakref.finalize(body, release)
    return StreamingResponse(body, media_type="text/event-stream",
                             headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"})


def changes(conn, now, run: str, cursor: dict):
    """What is new in `run` since the cursor's pose and claim ids, and what is live now."""
    r = store.get_run(conn, run)
    tick = r.tick(now)
    poses = store.poses_since(conn, r, cursor["pose"])
    claims = store.claims_since(conn, r, cursor["claim"])
    live = [store.waypoint_json(w, r, tick, s) for w, s in store.live_pheromones(conn, r, tick)]
    return r.to_json(now), tick, poses, claims, live, store.pheromones_laid(conn, r)


async def updates(the_nest, run: str, after_pose: int, after_claim: int):
    """Server-sent `update` events every STREAM_PERIOD while something changed, a keep-alive
    comment now and then while nothing does."""
    cursor = {"pose": after_pose, "claim": after_claim}
    last_pheromones, last_status, last_laid, quiet = None, None, None, 0
    yield "retry: 2000\n\n"
    while not the_nest.closing:
        run_json, tick, poses, claims, live, laid = await the_nest.read(
            lambda conn, now: changes(conn, now, run, cursor))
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
