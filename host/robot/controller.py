"""The CPFA on the robot (spec §2 and §6), with the simulator's decision code (sim.decisions): a
policy over the robot's body (host.robot.body.RobotBody), which holds the motions, the cameras,
the pose, the fix at the nest and the record; every decision and every random draw is here.

States, as the nest server names them: at_nest → travel → search → (survey → return) or
return → at_nest …, with avoid after an obstacle. One tick of the simulator is 0.5 s of
driving here, 8.15 cm at the iAnt's 16.3 cm/s:
- travel: straight legs; an uninformed traveller switches to searching with probability p_s
  per tick, so a leg lasts a geometric number of ticks (and ends at the 5 m fence, where it
  searches anyway); an informed one drives to its target and searches there;
- search: before each step give up with probability p_r; else turn by dθ ~ N(0, σ) clipped to
  [−π, π] (σ = ω, or the informed σ decaying from 4π), drive 8.15 cm, look down for a tag; a
  heading that would cross the fence is drawn again;
- a find: claim the tag at the nest server, survey the neighbourhood (36 turns of 10°,
  counting the other tags seen), c = 1 + that count;
- return: drive to within 50 cm of the beacon by dead reckoning, then localise (centre the
  beacon, read compass and ranger), closer again if needed; then the nest decisions: lay a
  pheromone if Pois(c, λ_lp) > U, go back by site fidelity if Pois(c, λ_sf) > U, else follow a
  waypoint chosen by the server, else go out uninformed.

Without the server the robot goes on with site fidelity alone (no waypoints) and its claims
and telemetry wait in the nest client's outbox. A camera failure stops the motors and ends
the run with a clear error; a lost serial link is reopened by the link and the step redone;
a beacon that cannot be found at the nest ends in a bounded spin and a logged failure.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from harvester_common import rules as decisions  # the shared rules, as the simulator compiles them
from harvester_common.params import NAMES

from harvester_common.units import SEARCH_STEP_CM

from .body import (BeaconFinder, Find, FrameSource, NestServer, Record, RobotBody, RobotGeometry,
                   RobotLink, Settings, TagDetector)
from .camera import CameraError
from .command_table import params_keys
from .link import FirmwareError, LinkError
from .localisation import Pose
from .nest_client import NestUnavailable

# PARAMS reply keys → the registry's names (harvester_common/params.py), from the firmware's table
# (firmware/protocol/params_keys.csv), matched by name, not by position.
FIRMWARE_PARAM_KEYS = params_keys()


def params_from_firmware(fields: dict) -> dict[str, float]:
    try:
        return {name: float(fields[key]) for key, name in FIRMWARE_PARAM_KEYS.items()}
    except (KeyError, ValueError) as exc:
        raise LinkError(f"the firmware's PARAMS reply lacks a CPFA parameter ({exc})") from None


class Controller:
    """The CPFA on one robot: run() forages trip after trip; record holds what it did.

    Args:
        link: the firmware, over the serial link.
        down_camera: the camera looking at the floor ahead, for tags.
        front_camera: the camera looking ahead, for the nest's beacon.
        tag_detector: reads tags in down-camera frames.
        beacon_detector: finds the beacon in front-camera frames (its calibration gives the
            distance).
        params: the 7 CPFA parameters by their registry names (harvester_common.params);
            other keys are ignored.
        rng: every random draw of the CPFA (p_s, p_r, the turns, the nest decisions), so a seed
            gives the same decisions.
        nest: the nest server; None runs with site fidelity alone and no claims or telemetry.
        geometry: where the sensors sit on the robot.
        settings: the fence, the localisation tolerances and the telemetry period.
        clock: seconds, monotonic: the wall clock on a robot, the simulated body's on a virtual
            one. Telemetry times and max_seconds count from the controller's creation.
        start_pose: where the robot stands at the start (cm from the beacon, heading in
            degrees).

    All but params and rng make the body (`body`, a RobotBody), which the calibration protocol
    drives too; record, pose, state, elapsed and known_tags are the body's.
    """

    def __init__(self, link: RobotLink, down_camera: FrameSource, front_camera: FrameSource,
                 tag_detector: TagDetector, beacon_detector: BeaconFinder, params: dict,
                 rng: np.random.Generator, nest: NestServer | None = None,
                 geometry: RobotGeometry = RobotGeometry(),
                 settings: Settings = Settings(), clock: Callable[[], float] = time.monotonic,
                 start_pose: Pose = Pose(0.0, 0.0, 0.0)):
        self.body = RobotBody(link, down_camera, front_camera, tag_detector, beacon_detector, nest=nest,
                              geometry=geometry, settings=settings, clock=clock, start_pose=start_pose)
        self.p = {name: float(params[name]) for name in NAMES}
        self.rng = rng
        self._next = None  # the next trip's (target, informed), once decided at the nest

    # ------------------------------------------------------------------ the body's, for readers

    @property
    def record(self) -> Record:
        return self.body.record

    @property
    def pose(self) -> Pose:
        return self.body.pose

    @property
    def state(self) -> str:
        return self.body.state

    @property
    def elapsed(self) -> float:
        """Seconds of the robot's clock since the controller started."""
        return self.body.elapsed

    @property
    def known_tags(self) -> set[str]:
        """Tag keys read by this robot, or known to be read by another."""
        return self.body.known_tags

    @property
    def nest(self) -> NestServer | None:
        return self.body.nest

    # ------------------------------------------------------------------ the CPFA

    def run(self, max_trips: int | None = None, max_seconds: float | None = None) -> Record:
        """Forages until the record holds max_trips trips or the robot's clock reaches
        max_seconds; a later call goes on where this one stopped."""
        b = self.body
        try:
            if self._next is None:
                b.enter("at_nest")
                self._next = self._first_trip()
            while (max_trips is None or b.record.trips < max_trips) and \
                    (max_seconds is None or b.elapsed < max_seconds):
                find = self._trip(*self._next)
                b.record.trips += 1
                self._next = self._at_nest(find)
        except (CameraError, FirmwareError):
            b.stop()
            b.event("error", {"what": "run ended"})
            raise
        finally:
            b.enter("idle")
            b.flush(force=True)
        return b.record

    def _first_trip(self):
        # Travel toward a uniformly random point on the edge: a random heading from the nest.
        return self.rng.uniform(0.0, 360.0), None

    def _trip(self, target, informed: str | None) -> Find | None:
        """Travel, search, maybe find and survey, return to the nest; the find or None."""
        b = self.body
        b.enter("travel")
        if informed is None:
            self._travel_uninformed(float(target))  # at the fence it searches anyway
            find = self._search(informed=False)
        else:
            x, y = target
            b.face(b.pose.bearing_to(x, y))
            b.drive_within_fence(b.pose.distance_to(x, y))
            find = self._search(informed=True)
        self._fix_where_it_stands(find)
        b.return_to_nest()
        return find

    def _fix_where_it_stands(self, find: Find | None) -> None:
        """After a search, with or without a find, the iAnt localises where it stands: it turns to
        the beacon, centres it and fixes (ultrasound within 300 cm, the beacon's size beyond), and
        a find is recorded at the fix (the iAnt-Arduino code's randomWalk: localize(), then the
        find's report). The find's offset from the robot is the camera's, a few cm: its error
        does not matter; the robot's own position is the fix's."""
        b = self.body
        before = b.pose
        fixed = b.localise()
        if find is None:
            return
        if fixed:
            find.x += b.pose.x - before.x
            find.y += b.pose.y - before.y
        b.event("find", {"tag": find.tag, "count": find.count, "queued": find.queued,
                         "x": round(find.x / 100.0, 4), "y": round(find.y / 100.0, 4), "fixed": fixed})

    def _travel_uninformed(self, heading: float) -> bool:
        self.body.face(heading)
        p_s = self.p["probability_switch_to_search"]
        ticks = self.rng.geometric(p_s) if p_s > 0 else 10 ** 6
        return self.body.drive_within_fence(ticks * SEARCH_STEP_CM)

    def _search(self, informed: bool) -> Find | None:
        b = self.body
        b.enter("search")
        b.forget_passed_over()
        omega = self.p["uninformed_search_variation"]
        steps = 0
        while True:
            if self.rng.uniform() < self.p["probability_return_to_nest"]:
                return None
            sigma = decisions.informed_sigma(omega, self.p["rate_informed_search_decay"], steps) if informed else omega
            turn = math.degrees(decisions.clip_turn(self.rng.normal(0.0, sigma) if sigma > 0 else 0.0))
            heading = b.pose.heading + turn
            for _ in range(20):  # a step that would cross the fence is drawn again, at random
                if b.room_to_fence(heading) >= SEARCH_STEP_CM:
                    break
                heading = self.rng.uniform(0.0, 360.0)
            else:
                heading = b.pose.bearing_to(0.0, 0.0)
            b.face(heading)
            _, blocked = b.drive(SEARCH_STEP_CM)
            steps += 1
            b.telemetry_pose()  # the dashboard draws the walk step by step
            if blocked:
                b.avoid()
                b.enter("search")
            for tag in b.search_look().tags:
                find = self._found(tag)
                if find is not None:
                    return find

    def _found(self, tag) -> Find | None:
        b = self.body
        if tag.tag_id is None:
            return None  # a code of another scheme on the floor is not a resource
        key = str(tag.tag_id)
        if key in b.known_tags:
            return None
        b.known_tags.add(key)
        x, y = b.tag_floor_position(tag)
        outcome = self.nest.claim(tag.payload, x / 100.0, y / 100.0) if self.nest is not None else None
        if outcome is not None and not outcome.granted:
            b.event("note", {"what": "tag already read", "tag": tag.payload, "by": outcome.robot})
            return None  # another robot read it first: not a find, search on
        find = Find(tag.payload, x, y, queued=outcome is None)
        find.count = 1 + len(b.survey(key))
        b.record.finds.append(find)
        return find

    def _at_nest(self, find: Find | None):
        """Delivery and the nest decisions (spec §2.6); returns the next trip's target. Its records
        are made at one moment, the robot standing still: queued as one."""
        with self.body.together():
            return self._decide_at_nest(find)

    def _decide_at_nest(self, find: Find | None):
        b = self.body
        b.enter("at_nest")
        if find is not None:
            b.event("deliver", {"tag": find.tag, "count": find.count})
            if decisions.lays_pheromone(float(find.count), self.p["rate_laying_pheromone"], self.rng.uniform()):
                if self.nest is not None:
                    self.nest.lay_pheromone(find.x / 100.0, find.y / 100.0, find.count)
                b.event("pheromone_laid", {"x": find.x / 100.0, "y": find.y / 100.0, "count": find.count})
        waypoint = None
        if self.nest is not None:
            try:
                waypoint = self.nest.pheromone_choice()
            except NestUnavailable:
                waypoint = None  # on site fidelity alone until the nest answers again
        choice = decisions.nest_decision(find is not None, float(find.count if find else 0),
                                         self.p["rate_site_fidelity"], waypoint is not None, self.rng.uniform(),
                                         b.settings.fidelity_draw_without_find)
        b.flush(force=True)
        if choice == decisions.GO_SITE_FIDELITY:
            b.record.decisions.append("site_fidelity")
            b.event("site_fidelity", {"x": find.x / 100.0, "y": find.y / 100.0})
            return (find.x, find.y), "site_fidelity"
        if choice == decisions.GO_PHEROMONE:
            b.record.decisions.append("pheromone")
            b.event("pheromone_followed", {"id": waypoint["id"]})
            return (waypoint["x"] * 100.0, waypoint["y"] * 100.0), "pheromone"
        b.record.decisions.append("uninformed")
        b.event("uninformed", {})
        return self.rng.uniform(0.0, 360.0), None
