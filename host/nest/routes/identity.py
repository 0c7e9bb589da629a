"""Health, who a token is, and the robots' tokens."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Request

from harvester_common import __version__
from harvester_common.errors import UserError

from .. import db, principals
from ..access import API, authenticated, nest, operator, refusals, viewer
from ..errors import NestError
from ..models import Health, NewPrincipal, NewToken, PrincipalInfo, WhoAmI
from ..principals import Principal

router = APIRouter(prefix=API)


@router.get("/health", tags=["meta"], response_model=Health)
async def health(request: Request):
    version = await nest(request).read(lambda conn, now: db.schema_version(conn))
    return {"status": "ok", "version": __version__, "schema_version": version}


@router.get("/whoami", tags=["meta"], response_model=WhoAmI, responses=refusals(401))
async def whoami(who: Principal = Depends(authenticated)):
    return {"name": who.name, "role": who.role}


@router.post("/robots", status_code=201, tags=["operator"], response_model=NewToken,
             responses=refusals(401, 403, 409, 413))
async def add_robot(body: NewPrincipal, request: Request, who: Principal = Depends(operator)):
    def add(conn, now):
        try:
            return principals.add(conn, body.name, "robot")
        except UserError as exc:  # a name already taken
            raise NestError(409, str(exc)) from None
    token = await nest(request).write(add)
    return {"name": body.name, "role": "robot", "token": token}


@router.get("/robots", tags=["viewer"], response_model=list[PrincipalInfo], responses=refusals(401, 403))
async def list_robots(request: Request, who=Depends(viewer)):
    rows = await nest(request).read(lambda conn, now: principals.listing(conn, "robot"))
    return [{k: r[k] for k in ("name", "role", "created_at")} for r in rows if not r["revoked_at"]]
