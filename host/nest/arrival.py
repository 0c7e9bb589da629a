"""When a request reached the nest: read from the nest's clock at the door (host.nest.app.NestApp),
before the body is parsed and validated and before the write waits in the writer's queue.

A robot's record is taken as made its `age_s` before it arrived (host.nest.store.Made), so the
nest's own delays between the door and the write do not make it younger: on loopback they are
a few milliseconds, and a route's first request after a start can take ten."""

from __future__ import annotations

KEY = "arrived"  # in the request's scope["state"], so starlette's request.state.arrived reads it


def stamp(scope: dict, now: float) -> None:
    scope["state"] = {**scope.get("state", {}), KEY: now}  # a fresh dict: the lifespan's is shared


def arrived(scope: dict) -> float | None:
    return scope.get("state", {}).get(KEY)
