"""The calibration protocol on the robot (paper §3.4, spec §7): rounds of travel, a pass over a
tag, the survey, and the return, driven through the robot's body (host.robot.body.RobotBody), the
one the CPFA forages with — the motions, the down camera, the survey and the fix at the nest are
the foraging code's, so what is measured is the robot that forages.

One round, from a fix at the nest:
1. travel to a remembered location: the point from which the down camera lies APPROACH_CM short
   of a tag of the plan (the robot's estimate of the tag, from the plan); it stops, reports its
   estimate and holds still for `hold_s` seconds, while the operator marks where it really
   stands (travel error);
2. a pass over the tag, as a search walks: 8.15 cm steps, a look down after each, until a tag is
   read (the find) or the camera is PASS_BEYOND_CM past the tag; the operator notes whether the
   camera's strip really went over the round's tag (resource detection); the find gives the
   position the robot records for it (localisation error);
3. after a find, the 36 × 10° survey, reporting which tags it saw (neighbour detection);
4. the return to the nest and its fix, which starts the next round.

Even rounds go to a tag within NEAR_CM of the beacon, odd ones to any tag of the plan: travel
error grows with the distance (a 2° compass bias puts the robot 3.5 cm to the side per metre),
and the down camera reads a strip 9.8 cm wide, so passes after long legs seldom go over their
tag; the near rounds give the detection trials, the far ones the range of distances.

Everything goes to the nest as `note` events (`what = "calibration"`); nothing is claimed, so
the tags stay readable for every round. `witness` (virtual trials only) is told of each step so
that the virtual field can write the operator's sheet from its ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from host.robot.body import SEARCH_STEP_CM, RobotBody
from host.robot.localisation import Pose

APPROACH_CM = 24.0  # the down camera's centre stops this far short of the tag
PASS_BEYOND_CM = 10.0  # and a pass ends this far past it
MIN_TARGET_CM = 80.0  # targets nearer the beacon leave no room to travel
NEAR_CM = 160.0  # every other round goes to a tag this near the beacon (see Calibration)
NOTE = "calibration"


@dataclass(frozen=True)
class Target:
    tag: str  # the payload, T000 …
    x: float  # planned position, cm from the beacon
    y: float


def targets_from_plan(plan) -> list[Target]:
    return [Target(t.tag, t.x_cm, t.y_cm) for t in plan.tags if math.hypot(t.x_cm, t.y_cm) >= MIN_TARGET_CM]


class Calibration:
    """The protocol over one robot's body (host.robot.body.RobotBody); run() does the rounds."""

    def __init__(self, body: RobotBody, targets: list[Target], rng: np.random.Generator,
                 sleep: Callable[[float], None], hold_s: float = 0.0,
                 witness: Callable[..., None] | None = None, out: Callable[[str], None] = lambda line: None):
        if not targets:
            raise ValueError(f"the plan has no tag at least {MIN_TARGET_CM:g} cm from the beacon")
        self.body = body
        self.targets = targets
        self.rng = rng
        self.sleep = sleep
        self.hold_s = hold_s
        self.witness = witness or (lambda *a, **k: None)
        self.out = out  # a line per stop, for the operator's sheet
        self.rounds = 0
        self.near = [t for t in targets if math.hypot(t.x, t.y) <= NEAR_CM] or targets

    def _note(self, step: str, data: dict) -> None:
        self.body.event("note", {"what": NOTE, "step": step, "round": self.rounds, **data})

    def run(self, rounds: int | None = None, max_seconds: float | None = None) -> int:
        """Rounds until `rounds` or the robot's clock reaches max_seconds; returns the rounds done."""
        b = self.body
        try:
            b.enter("at_nest")
            b.return_to_nest()  # the first fix
            while (rounds is None or self.rounds < rounds) and (max_seconds is None or b.elapsed < max_seconds):
                pool = self.near if self.rounds % 2 == 0 else self.targets
                self._round(pool[int(self.rng.integers(len(pool)))])
                self.rounds += 1
        finally:
            b.enter("idle")
            b.flush(force=True)
        return self.rounds

    def _round(self, t: Target) -> None:
        b, g = self.body, self.body.geometry
        start = b.pose
        bearing = start.bearing_to(t.x, t.y)
        back = APPROACH_CM + g.down_offset_cm
        bearing_rad = math.radians(bearing)
        px, py = t.x - back * math.sin(bearing_rad), t.y - back * math.cos(bearing_rad)
        common = {"tag": t.tag, "start": [round(start.x, 2), round(start.y, 2)], "target": [round(px, 2), round(py, 2)]}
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
        self.witness("stop", self.rounds)
        self._note("stop", {**common, "estimate": [round(b.pose.x, 2), round(b.pose.y, 2)], "detours": detours})
        b.flush(force=True)
        self.out(f"round {self.rounds}: stopped short of {t.tag}; mark the floor under the robot's centre "
                 f"(robot's estimate {b.pose.x:.0f}, {b.pose.y:.0f} cm); holding {self.hold_s:g} s")
        if self.hold_s > 0:
            self.sleep(self.hold_s)
        # 2. the pass over the tag
        b.enter("search")
        b.face(b.pose.bearing_to(t.x, t.y))
        self.witness("pass_start", self.rounds)
        reads: list[list] = []  # [payload, x, y] of each tag read, in order: the first is the find
        detected = obstructed = False
        steps = math.ceil((APPROACH_CM + PASS_BEYOND_CM) / SEARCH_STEP_CM)
        for _ in range(steps):
            _, blocked = b.drive(SEARCH_STEP_CM)
            b.telemetry_pose()
            if blocked:
                obstructed = True
                break
            for tag in b.look_down():
                if tag.tag_id is None or any(r[0] == tag.payload for r in reads):
                    continue
                x, y = b.tag_floor_position(tag)
                reads.append([tag.payload, round(x, 2), round(y, 2)])
                self.witness("read", self.rounds, tag=tag.payload, estimate=Pose(b.pose.x, b.pose.y, b.pose.heading))
                detected = detected or tag.payload == t.tag
            if reads:  # a find ends the pass, as it ends a search
                break
        self.witness("pass_end", self.rounds)
        self._note("pass", {**common, "detected": detected, "obstructed": obstructed, "reads": reads})
        # 3. the survey at the find
        if reads:
            seen = b.survey(_tag_key(reads[0][0]))
            self._note("survey", {**common, "found": reads[0][0], "seen": sorted(int(k) for k in seen)})
        b.flush(force=True)
        # 4. home, and the fix
        b.return_to_nest()
        b.enter("at_nest")


def _tag_key(payload: str) -> str:
    from host.robot.tags import parse_qr_payload

    return str(parse_qr_payload(payload))


def calibrate_app(app, plan, seed: int, hold_s: float, rounds: int | None = None, minutes: float | None = None,
                  witness: Callable[..., None] | None = None) -> int:
    """The rounds on an opened robot app (host.robot.app.RobotApp): `harvester robot
    --calibration-plan` on a real robot, and every robot of `harvester trial --virtual --calibration`."""
    cal = Calibration(app.controller.body, targets_from_plan(plan),
                      np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(3,))),
                      sleep=app.o.clock.sleep, hold_s=hold_s, witness=witness, out=app.out)
    return cal.run(rounds=rounds, max_seconds=None if minutes is None else minutes * 60.0)
