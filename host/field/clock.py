"""One simulated clock for a whole virtual field: the world, every robot's app and its firmware.

The parts of a virtual trial are the real robot apps, with their blocking serial reads and sleeps,
but only one of them runs at a time: the one holding the baton. A part gives the baton up whenever
it waits — for a serial byte, a timeout, a sleep — and the clock then hands it to the waiting part
due first (ties by the order the parts joined). Since only one runs, the parts are greenlets (the
`greenlet` library's coroutines, each with its own stack) in the thread that runs the clock, not
threads of their own: handing the baton over is a switch of stacks, about a microsecond, where
waking another thread and passing it the GIL took tens. When every part
waits, the clock moves on to the earliest wake-up, stepping the world (the firmwares' motions,
the bodies) in quanta of at most `quantum` seconds, and stops early where a step gives a part
what it waits for (a reply, an event).

So simulated time passes only while every part waits, and a part's own work (vision, HTTP to
the nest, logging) takes no simulated time: the same seed gives the same trial at any `speed`
and under any load. `speed` (simulated seconds per wall second) only throttles; None runs as
fast as the machine goes.

The clock offers what the robot app asks of a clock: monotonic() and sleep(seconds), plus
wait_until(t, ready) for the serial port (wake at t, or as soon as ready() holds).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import greenlet


class Killed(BaseException):
    """Raised inside a part the trial has killed (an app process that dies): a BaseException, so
    the app's own error handling cannot swallow it."""


@dataclass(eq=False)
class Part:
    name: str
    index: int
    fn: Callable[[], None] | None = None
    glet: greenlet.greenlet | None = None  # made at its first turn, as a child of the clock's
    wake: float = 0.0
    ready: Callable[[], bool] | None = None
    waiting: bool = True  # a new part waits for its first turn
    alive: bool = True
    killed: bool = False
    error: BaseException | None = None

    def due(self, now: float) -> bool:
        return self.waiting and (self.wake <= now or (self.ready is not None and self.ready()))


class SimClock:
    # 50 ms quanta: about an SRF05 ranging cycle, a sixth of the firmware's 300 ms heartbeat.
    def __init__(self, quantum: float = 0.05, speed: float | None = None, start: float = 0.0):
        if quantum <= 0:
            raise ValueError("quantum must be positive")
        self.quantum = quantum
        self.speed = speed
        self.now = start
        self._parts: list[Part] = []
        self._running: dict[greenlet.greenlet, Part] = {}  # a part's greenlet → the part
        self._hub: greenlet.greenlet | None = None  # the clock's own: run()'s
        self._world: list[Callable[[float, float], None]] = []
        self._wall0: float | None = None
        self._sim0 = start
        self.switches = 0  # baton hand-overs, for the benchmark

    # ------------------------------------------------------------------ what the app uses

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.wait_until(self.now + max(0.0, float(seconds)))

    def wait_until(self, t: float, ready: Callable[[], bool] | None = None) -> None:
        """Gives up the baton until simulated time t, or until ready() holds after a world step."""
        part = self._running.get(greenlet.getcurrent())
        if part is None:
            raise RuntimeError("only a part of the field (started with SimClock.spawn) can wait on its clock")
        if part.killed:
            raise Killed(part.name)
        part.wake, part.ready, part.waiting = max(t, self.now), ready, True
        self._hub.switch()  # back to the clock, which switches here again at this part's turn
        part.waiting, part.ready = False, None
        if part.killed:
            raise Killed(part.name)

    # ------------------------------------------------------------------ parts and the world

    def add_world(self, step: Callable[[float, float], None]) -> None:
        """step(t0, t1) advances something of the world from t0 to t1 (called in order)."""
        self._world.append(step)

    def spawn(self, name: str, fn: Callable[[], None], at: float | None = None) -> Part:
        """Adds fn as a new part; it first runs at simulated time `at` (default: now)."""
        part = Part(name, len(self._parts), fn=fn, wake=self.now if at is None else at)
        self._parts.append(part)
        return part

    def kill(self, part: Part) -> None:
        """The part dies at its next turn: it runs now and its wait raises Killed."""
        part.killed = True
        part.wake, part.ready = self.now, None

    def run(self) -> None:
        """Runs the parts until all have ended, in this thread (the one that owns the trial)."""
        if self._hub is not None:
            raise RuntimeError("the clock is already running")
        self._hub = greenlet.getcurrent()
        self._wall0 = time.monotonic()
        self._sim0 = self.now
        try:
            while (part := self._next()) is not None:
                self.switches += 1
                if part.glet is None:
                    part.glet = greenlet.greenlet(self._body)
                    self._running[part.glet] = part
                part.glet.switch(part)
        finally:
            self._hub = None

    @property
    def parts(self) -> list[Part]:
        return list(self._parts)

    def _body(self, part: Part) -> None:
        part.waiting = False
        try:
            if not part.killed:
                part.fn()
        except Killed:
            pass
        except BaseException as exc:  # kept for the trial to report; the field goes on
            part.error = exc
        finally:
            part.alive = part.waiting = False
            self._running.pop(part.glet, None)
        # returning ends the greenlet and goes back to its parent, the clock's run()

    def _next(self) -> Part | None:
        """The part whose turn it is, moving the world on while every part waits; None when all have
        ended. The due part first woken wins (min(wake, now)), ties by the order the parts joined."""
        while True:
            now, best, best_key, waiting, live = self.now, None, None, [], False
            for p in self._parts:  # one pass: this runs at every hand-over
                if not p.alive:
                    continue
                live = True
                if p.waiting:
                    waiting.append(p)
                    if p.wake <= now or (p.ready is not None and p.ready()):
                        key = (min(p.wake, now), p.index)
                        if best is None or key < best_key:
                            best, best_key = p, key
            if best is not None:
                return best
            if not live:
                return None
            if not waiting:  # a part runs without the baton: cannot happen; never spin
                raise RuntimeError("the field's clock lost its baton")
            self._advance(min(p.wake for p in waiting), waiting)

    def _advance(self, target: float, waiting: list[Part]) -> None:
        while self.now < target:
            t1 = min(target, self.now + self.quantum)
            for step in self._world:
                step(self.now, t1)
            self.now = t1
            if self.speed is not None and self._wall0 is not None:
                ahead = self._wall0 + (self.now - self._sim0) / self.speed - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
            if any(p.ready is not None and p.ready() for p in waiting):
                return
