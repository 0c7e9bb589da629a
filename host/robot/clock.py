"""The clock the robot app runs on. On a robot it is the wall clock; in a virtual field it is the
field's simulated clock (host.field.clock.SimClock), which offers the same two calls, so every
timeout, heartbeat and back-off of the app is counted in the field's time."""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def monotonic(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class WallClock:
    monotonic = staticmethod(time.monotonic)
    sleep = staticmethod(time.sleep)


WALL_CLOCK = WallClock()
