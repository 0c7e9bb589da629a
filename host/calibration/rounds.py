"""The calibration protocol on the robot (paper §3.4, spec §7), driven through the robot's body
(host.robot.body.RobotBody), the one the CPFA forages with: its motions, its search step with the
alignment on a tag, its survey and its fix by the beacon are the foraging code's, so what is
measured is the robot that forages.

One round, from a fix at the nest:
1. **travel** to a remembered location (a point of the floor drawn at random, uniform over its
   area: every bearing and distance alike): it stops and holds still `hold_s` seconds while the operator marks where its
   centre really stands (travel error: the mark against the target);
2. **localisation** there, as after every search: it turns to the beacon, centres it and fixes
   (compass and ultrasound, the beacon's size beyond the ranger's reach), and reports the fix;
   having only turned in place since the mark, the mark is the truth (localisation error: the fix
   against the mark, every round: nothing is left out for a tag that was not read);
3. **resource detection**: it asks the operator to set it down facing the nearest tag, the down
   camera PLACE_CM short of it (a tag of a pile, so the survey has neighbours to see), and holds `hold_s`; then it searches straight ahead in search steps,
   aligning on a tag as it does when foraging, and reports what it read; the operator notes whether
   the tag lay wholly under the camera when it stopped aligning (a detection trial);
4. **neighbour detection**: where it was set down, the 36 × 10° survey without aligning, reporting
   which tags it saw (but the one it read); the operator marks where the robot's centre stood (the
   survey's footprint is the ring of floor its down camera sweeps round that point);
5. the fix where it stands, the **return** to the nest and its fix, which starts the next round.

Even rounds go to a point within NEAR_CM of the beacon, odd ones to any point inside the fence (less
its margin), so the distances cover the floor; a leg is at least MIN_LEG_CM and passes clear of the
beacon.

Everything goes to the nest as `note` events (`what = "calibration"`); nothing is claimed, so the
tags stay readable for every round. `witness` is told of each step: a virtual trial's operator
uses it to mark the floor and set the robot down from the field's ground truth; on a real robot
the operator does both by hand while the robot holds still.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from harvester_common.units import SEARCH_STEP_CM
from host.robot.body import RobotBody
from host.robot.tags import parse_qr_payload

PLACE_CM = 16.0  # a detection trial starts with the down camera's centre this far short of the tag
DETECTION_STEPS = 5  # search steps ahead before a detection trial gives up (40 cm)
MIN_TARGET_CM = 80.0  # targets nearer the beacon leave no room to travel
NEAR_CM = 250.0  # every other round goes to a tag this near the beacon
MIN_LEG_CM = 80.0  # a leg shorter than this measures the fix it starts from more than the travel
NOTE = "calibration"


@dataclass(frozen=True)
class Target:
    """A remembered location: a point of the floor, cm from the beacon."""
    x: float
    y: float


def draw_target(rng: np.random.Generator, start, outer_cm: float) -> Target:
    """A point uniform over the floor's area between MIN_TARGET_CM and outer_cm from the beacon, at
    least MIN_LEG_CM from the start and with a leg clear of the beacon (drawn again until so): every
    bearing and distance alike, so no pile of the plan weighs on the lines."""
    for _ in range(1000):
        r = math.sqrt(rng.uniform(MIN_TARGET_CM ** 2, outer_cm ** 2))
        a = rng.uniform(0.0, 2.0 * math.pi)
        t = Target(r * math.sin(a), r * math.cos(a))
        if math.hypot(t.x - start.x, t.y - start.y) >= MIN_LEG_CM and _clear_of_beacon(start.x, start.y, t.x, t.y):
            return t
    return t  # (never reached on a floor wider than a leg)


class Calibration:
    """The protocol over one robot's body; run() does the rounds."""

    def __init__(self, body: RobotBody, rng: np.random.Generator, sleep: Callable[[float], None],
                 hold_s: float = 0.0, witness: Callable[..., None] | None = None,
                 out: Callable[[str], None] = lambda line: None):
        self.body = body
        self.far_cm = body.settings.fence_cm * (1.0 - body.settings.fence_margin)  # inside the fence
        if self.far_cm <= NEAR_CM:
            raise ValueError(f"the fence ({body.settings.fence_cm:g} cm) leaves no room for the rounds")
        self.rng = rng
        self.sleep = sleep
        self.hold_s = hold_s
        self.witness = witness or (lambda *a, **k: None)
        self.out = out  # a line per stop, for the operator's sheet
        self.rounds = 0
        self.counted = 0  # rounds whose leg met nothing on the way (another robot spoils a trial: it is done again)

    def _note(self, step: str, data: dict) -> None:
        self.body.event("note", {"what": NOTE, "step": step, "round": self.rounds, **data})

    def _hold(self, line: str) -> None:
        self.out(f"round {self.rounds}: {line}; holding {self.hold_s:g} s")
        self.body.flush(force=True)
        if self.hold_s > 0:
            self.sleep(self.hold_s)

    def run(self, rounds: int | None = None, max_seconds: float | None = None) -> int:
        """Rounds until `rounds` of them had a clear leg (the paper's 20 trials a robot: a leg that had
        to go round another robot is done again) or the robot's clock reaches max_seconds; returns
        the rounds done."""
        b = self.body
        try:
            b.enter("at_nest")
            b.return_to_nest()  # the first fix
            while (rounds is None or self.counted < rounds) and (max_seconds is None or b.elapsed < max_seconds):
                self._round(draw_target(self.rng, b.pose, NEAR_CM if self.rounds % 2 == 0 else self.far_cm))
                self.rounds += 1
        finally:
            b.enter("idle")
            b.flush(force=True)
        return self.rounds

    def _round(self, t: Target) -> None:
        b, g = self.body, self.body.geometry
        start = b.pose
        px, py = t.x, t.y
        common = {"start": [round(start.x, 2), round(start.y, 2)], "target": [round(px, 2), round(py, 2)]}
        self.witness("start", self.rounds)
        # 1. travel to a remembered location, around what blocks the way
        b.enter("travel")
        detours = 0
        for _ in range(4):
            b.face(b.pose.bearing_to(px, py))
            remaining = b.pose.distance_to(px, py)
            if remaining < 1.0:
                break
            _, blocked = b.drive(remaining)
            if not blocked:
                break
            detours += 1
            b.avoid()
            b.enter("travel")
        self.counted += detours == 0
        self.witness("stop", self.rounds)
        self._note("stop", {**common, "estimate": [round(b.pose.x, 2), round(b.pose.y, 2)], "detours": detours})
        self._hold(f"stopped at its target ({px:.0f}, {py:.0f} cm); mark the floor under the robot's centre "
                   f"(robot's estimate {b.pose.x:.0f}, {b.pose.y:.0f} cm)")
        # 2. the fix where it stands, as after a search
        fixed = b.localise()
        self._note("fix", {**common, "fixed": fixed, "estimate": [round(b.pose.x, 2), round(b.pose.y, 2)],
                           "source": b.record.fixes[-1][2] if fixed and b.record.fixes else None})
        # 3. a detection trial: set down before a tag, a search straight ahead with the alignment
        self._hold("set the robot down facing the nearest tag, its down camera "
                   f"{PLACE_CM:g} cm short of it (robot's centre {PLACE_CM + g.down_offset_cm:g} cm short)")
        self.witness("place", self.rounds)
        b.enter("search")
        read = None
        aligned = False
        for _ in range(DETECTION_STEPS):
            _, blocked = b.drive(SEARCH_STEP_CM)
            if blocked:
                break
            look = b.search_look()
            aligned = aligned or look.aligned
            if look.tags:
                read = look.tags[0]
                break
            if look.aligned:  # it aligned on a tag and could not read it: the trial is over
                break
        self.witness("aligned", self.rounds)
        self._note("detection", {"aligned": aligned, "read": None if read is None else read.payload})
        # 4. the survey where it was set down (the paper's neighbour trials: a 360° scan every
        # 10°, without aligning), leaving out the tag it read
        seen = b.survey("" if read is None else str(parse_qr_payload(read.payload)))
        self.witness("survey", self.rounds, found=None if read is None else read.payload)
        self._note("survey", {"found": None if read is None else read.payload, "seen": sorted(int(k) for k in seen)})
        b.flush(force=True)
        # 5. the fix where it was set down, home, and the fix there
        b.localise()
        b.return_to_nest()
        b.enter("at_nest")


BEACON_CLEAR_CM = 35.0  # the beacon's radius, a robot's, and room


def _clear_of_beacon(x0: float, y0: float, x1: float, y1: float) -> bool:
    """Whether the straight leg from (x0, y0) to (x1, y1) passes at least BEACON_CLEAR_CM from it."""
    dx, dy = x1 - x0, y1 - y0
    length2 = dx * dx + dy * dy
    u = 0.0 if length2 == 0 else max(0.0, min(1.0, -(x0 * dx + y0 * dy) / length2))
    return math.hypot(x0 + u * dx, y0 + u * dy) >= BEACON_CLEAR_CM


def calibrate_app(app, plan, seed: int, hold_s: float, rounds: int | None = None, minutes: float | None = None,
                  witness: Callable[..., None] | None = None) -> int:
    """The rounds on an opened robot app (host.robot.app.RobotApp): `harvester robot
    --calibration-plan` on a real robot, and every robot of `harvester trial --virtual --calibration`."""
    body = app.controller.body
    if not plan.tags:
        raise ValueError("the calibration plan has no tags for the detection trials")
    cal = Calibration(body, np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(3,))),
                      sleep=app.o.clock.sleep, hold_s=hold_s, witness=witness, out=app.out)
    return cal.run(rounds=rounds, max_seconds=None if minutes is None else minutes * 60.0)
