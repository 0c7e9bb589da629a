"""The nest's HTTP routes, one router per kind of caller's business; host.nest.app includes them
in this order (the order of the OpenAPI description)."""

from . import dashboard, identity, robot_writes, runs, views

ROUTERS = (identity.router, runs.router, robot_writes.router, views.router, dashboard.router)
