"""Who may call what: the API's prefix, the bearer token, and the one authorisation check.

Every route states the role it needs with one of the dependencies below (`authenticated`,
`operator`, `viewer`, `robot_self`); the telemetry fast path (host.nest.fastpath) uses the same
`robot_self_refusal`, so a robot may write only as itself on either path.
"""

from __future__ import annotations

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .errors import NestError
from .models import Error
from .principals import Principal

API = "/api/v1"

bearer = HTTPBearer(auto_error=False, description="a robot's, operator's or viewer's token")


def nest(request: Request):
    """The app's shared state (host.nest.app.Nest)."""
    return request.app.state.nest


def refusals(*codes: int) -> dict:
    """The OpenAPI description of a route's refusals."""
    text = {401: "no valid token", 403: "this token may not do this", 404: "no such run",
            409: "conflict (see the detail)", 413: "body too large", 422: "invalid input",
            429: "too many event streams open with this token"}
    return {c: {"model": Error, "description": text[c]} for c in codes if c != 422}


def robot_self_refusal(who: Principal | None, robot: str) -> NestError | None:
    """Why `who` may not write as robot `robot` (None: it may)."""
    if who is None:
        return NestError(401, "unknown or revoked token")
    if who.role != "robot":
        return NestError(403, f"{who.name} is a {who.role}: only robots write here")
    if who.name != robot:
        return NestError(403, f"robot {who.name} cannot write as robot {robot}")
    return None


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
    """A viewer's or operator's token; no token at all when the nest serves with --open-view."""
    if request.app.state.open_view:
        return None
    who = await authenticated(request, cred)
    if who.role not in ("viewer", "operator"):
        raise NestError(403, f"{who.name} is a {who.role}: this needs a viewer token")
    return who


async def robot_self(robot: str, who: Principal = Depends(authenticated)) -> Principal:
    refusal = robot_self_refusal(who, robot)
    if refusal is not None:
        raise refusal
    return who
