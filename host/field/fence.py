"""The fence in a virtual trial's ground truth: every crossing of it, as an episode.

A robot keeps its 5 m fence on its own dead-reckoning estimate (host.robot.body: 6 % of
the fence held back as a margin), so its true position can lie beyond the fence while the estimate
lies within it. The watch is a step of the trial's world (host.field.clock.SimClock.add_world): after
every quantum of the clock (50 ms at most) it reads each robot's true distance from the beacon,
so a crossing is seen to within a quantum, and it adds nothing to the trial's wake-ups (the trial
is the same with or without it). A crossing begins when the true distance goes past the fence and
ends when it comes back; it is then matched with the robot's estimate: the last pose the robot
had reported to the nest at or before its farthest point (by the nest's clock, when the pose
arrived: what the nest knew of it then).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import asdict, dataclass, replace

from harvester_common.units import FENCE_CM, TICK_S  # the fence, the nest's run-clock tick


@dataclass
class Crossing:
    robot: str
    start_s: float  # simulated seconds: the first quantum the robot was seen beyond the fence
    end_s: float | None  # the first quantum it was back within (None: beyond when the trial ended)
    farthest_s: float
    true_cm: float  # the farthest true distance from the beacon in the episode
    estimate_cm: float | None = None  # the robot's estimated distance then (its last reported pose)
    estimate_age_s: float | None = None  # how long before farthest_s that pose reached the nest

    def to_json(self) -> dict:
        out = asdict(self)
        for k in ("start_s", "end_s", "farthest_s", "estimate_age_s"):
            out[k] = None if out[k] is None else round(out[k], 2)
        for k in ("true_cm", "estimate_cm"):
            out[k] = None if out[k] is None else round(out[k], 1)
        return out


class FenceWatch:
    """Each robot's true distance from the beacon after every world step: the crossings of the
    fence, and the farthest distance each robot reached."""

    def __init__(self, names: list[str], bodies: list, fence_cm: float = FENCE_CM):
        self.names = list(names)
        self.bodies = list(bodies)
        self.fence_cm = float(fence_cm)
        self.farthest_cm = [0.0] * len(self.names)
        self.closed: list[Crossing] = []
        self._open: list[Crossing | None] = [None] * len(self.names)

    def step(self, t0: float, t1: float) -> None:
        for i, body in enumerate(self.bodies):
            d = math.hypot(body.x, body.y)
            if d > self.farthest_cm[i]:
                self.farthest_cm[i] = d
            now = self._open[i]
            if d > self.fence_cm:
                if now is None:
                    self._open[i] = Crossing(self.names[i], t1, None, t1, d)
                elif d > now.true_cm:
                    now.farthest_s, now.true_cm = t1, d
            elif now is not None:
                now.end_s = t1
                self.closed.append(now)
                self._open[i] = None

    def crossings(self) -> list[Crossing]:
        """Every episode so far, in order of its start (one still open has end_s None)."""
        return sorted(self.closed + [c for c in self._open if c is not None], key=lambda c: (c.start_s, c.robot))

    def farthest(self) -> dict[str, float]:
        return dict(zip(self.names, self.farthest_cm))


def with_estimates(crossings: list[Crossing], poses) -> list[Crossing]:
    """Each crossing (a copy) with the robot's estimate at its farthest point: the last of the
    robot's poses (the nest's rows: robot, tick, x m, y m, in the order they were reported) to
    have reached the nest at or before then. None when the robot had reported no pose yet."""
    reported: dict[str, list[tuple[float, float]]] = {}
    for robot, tick, x, y in poses:
        reported.setdefault(robot, []).append((tick * TICK_S, math.hypot(x, y) * 100.0))
    for rows in reported.values():
        rows.sort(key=lambda r: r[0])  # stable: among poses that arrived together, the last reported last
    out = []
    for c in crossings:
        rows = reported.get(c.robot, [])
        times = [t for t, _ in rows]
        # (the nest stores ticks as seconds since the epoch over 0.5: good to about a microsecond)
        k = bisect.bisect_right(times, c.farthest_s + 1e-3) - 1
        if k < 0:
            out.append(replace(c, estimate_cm=None, estimate_age_s=None))
        else:
            out.append(replace(c, estimate_cm=rows[k][1], estimate_age_s=max(0.0, c.farthest_s - times[k])))
    return out
