"""What a robot writes into its run, as itself only (access.robot_self): claims of tags read,
pheromone waypoints, the choice of a waypoint to follow, telemetry. Telemetry's common case is
answered before it reaches here, by host.nest.fastpath, with the same check and store call."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse

from .. import arrival, store
from ..access import API, nest, refusals, robot_self
from ..models import (Claim, ClaimAnswer, ClaimRefusal, Empty, NewPheromone, PheromoneChoice, Telemetry,
                      TelemetryAnswer, Waypoint)
from ..principals import Principal
from .runs import RunName

router = APIRouter(prefix=API + "/runs/{run}/robots/{robot}")


@router.post("/claims", tags=["robot"], response_model=ClaimAnswer,
             responses={**refusals(401, 403, 404, 413),
                        409: {"model": ClaimRefusal, "description": "the tag was already read (or the "
                              "claim was made after the run's stop or before its start, or the request id "
                              "was used for another tag)"}})
async def claim(run: RunName, robot: str, body: Claim, request: Request,
                who: Principal = Depends(robot_self)):
    came = arrival.arrived(request.scope)
    status, answer = await nest(request).write(
        lambda conn, now: store.claim_tag(conn, now, run, robot, body.tag, body.request_id,
                                          body.x, body.y, body.age_s, came))
    return JSONResponse(answer, status_code=status)


@router.post("/pheromones", status_code=201, tags=["robot"],
             response_model=Waypoint, responses=refusals(401, 403, 404, 409, 413))
async def lay_pheromone(run: RunName, robot: str, body: NewPheromone, request: Request,
                        who: Principal = Depends(robot_self)):
    came = arrival.arrived(request.scope)
    return await nest(request).write(
        lambda conn, now: store.lay_pheromone(conn, now, run, robot, body.x, body.y, body.count,
                                              body.request_id, body.age_s, came))


@router.post("/pheromone-choice", tags=["robot"],
             response_model=PheromoneChoice, responses=refusals(401, 403, 404, 409))
async def pheromone_choice(run: RunName, robot: str, request: Request, body: Empty | None = None,
                           who: Principal = Depends(robot_self)):
    return await nest(request).write(
        lambda conn, now: store.choose_pheromone(conn, now, run, robot))


@router.post("/telemetry", tags=["robot"], response_model=TelemetryAnswer,
             responses=refusals(401, 403, 404, 409, 413))
async def telemetry(run: RunName, robot: str, body: Telemetry, request: Request,
                    who: Principal = Depends(robot_self)):
    poses = [p.model_dump() for p in body.poses]
    events = [e.model_dump() for e in body.events]
    came = arrival.arrived(request.scope)
    return await nest(request).write(
        lambda conn, now: store.add_telemetry(conn, now, run, robot, poses, events, came))
