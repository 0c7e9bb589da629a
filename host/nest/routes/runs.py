"""Runs: an operator starts and stops them; every token may read them."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request

from .. import store
from ..access import API, authenticated, nest, operator, refusals, viewer
from ..errors import NestError
from ..models import NewRun, RunInfo
from ..principals import Principal

router = APIRouter(prefix=API)
RunName = str


@router.post("/runs", status_code=201, tags=["operator"], response_model=RunInfo,
             responses=refusals(401, 403, 409, 413))
async def start_run(body: NewRun, request: Request, who: Principal = Depends(operator)):
    fields = body.model_dump()

    def start(conn, now):
        return store.start_run(conn, now, started_by=who.name, **fields).to_json(now)
    return await nest(request).write(start)


@router.get("/runs", tags=["viewer"], response_model=list[RunInfo], responses=refusals(401, 403))
async def list_runs(request: Request, who=Depends(viewer)):
    return await nest(request).read(
        lambda conn, now: [r.to_json(now) for r in store.list_runs(conn)])


@router.get("/runs/current", tags=["robot"], response_model=RunInfo, responses=refusals(401, 404))
async def current_run(request: Request, who: Principal = Depends(authenticated)):
    def current(conn, now):
        run = store.current_run(conn)
        if run is None:
            raise NestError(404, "no run is active")
        return run.to_json(now)
    return await nest(request).read(current)


@router.get("/runs/{run}", tags=["robot"], response_model=RunInfo, responses=refusals(401, 404))
async def get_run(run: RunName, request: Request, who: Principal = Depends(authenticated)):
    return await nest(request).read(lambda conn, now: store.get_run(conn, run).to_json(now))


@router.post("/runs/{run}/stop", tags=["operator"], response_model=RunInfo,
             responses=refusals(401, 403, 404, 409))
async def stop_run(run: RunName, request: Request, who: Principal = Depends(operator)):
    return await nest(request).write(lambda conn, now: store.stop_run(conn, now, run).to_json(now))
