"""The CPFA on the robot (spec §2 and §6), with the simulator's decision code (sim.decisions).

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

import logging
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

import numpy as np

from harvester_common.params import NAMES
from sim import decisions

from . import board
from .camera import CameraError
from .command_table import params_keys
from .link import FirmwareError, LinkError, MotionLost
from .localisation import Pose, distance_to_fence, nest_fix, turn_between
from .nest_client import NestUnavailable

if TYPE_CHECKING:
    from .beacon import BeaconSighting
    from .nest_client import ClaimResult
    from .protocol import Event
    from .tags import Tag

log = logging.getLogger(__name__)

TICK_S = 0.5
SPEED_CM_S = 16.3
SEARCH_STEP_CM = 8.15  # 0.5 s of driving after each turn
SURVEY_STEPS, SURVEY_STEP_DEG = 36, 10.0
FENCE_CM = 500.0
NEST_CM = 50.0  # a returning robot stops within this of the beacon
MAX_DRIVE_CM = float(board.value("DRIVE_MAX_CM"))  # the firmware's longest DRIVE
OBSTACLE_CLEAR_CM = 30.0

# PARAMS reply keys → the registry's names (harvester_common/params.py), from the firmware's table
# (firmware/protocol/params_keys.csv), matched by name, not by position.
FIRMWARE_PARAM_KEYS = params_keys()


def params_from_firmware(fields: dict) -> dict[str, float]:
    try:
        return {name: float(fields[key]) for key, name in FIRMWARE_PARAM_KEYS.items()}
    except (KeyError, ValueError) as exc:
        raise LinkError(f"the firmware's PARAMS reply lacks a CPFA parameter ({exc})") from None


@dataclass(frozen=True)
class RobotGeometry:
    """Where the sensors sit on the robot (cm from its centre of rotation)."""
    robot_radius_cm: float = 10.0  # to the front: the ranger and the front camera
    down_offset_cm: float = 12.0  # to the centre of the down camera's view, straight ahead
    down_px_per_cm: float = 50.0  # scale of the down camera on the floor (640 × 480 → 12.8 × 9.6 cm)


@dataclass(frozen=True)
class Settings:
    fence_cm: float = FENCE_CM
    # Dead reckoning drifts a few per cent between fixes: keep this fraction of the fence in
    # hand so the true position stays inside it.
    fence_margin: float = 0.06
    fidelity_draw_without_find: bool = False  # spec §2.6's alternative reading (iAnt-Sim)
    centre_tolerance_deg: float = 1.0
    centre_attempts: int = 6
    beacon_search_turn_deg: float = 30.0
    beacon_search_turns: int = 12  # one full turn, then give up: never an endless spin
    localise_rounds: int = 3
    flush_every_s: float = 2.0


@dataclass
class Find:
    tag: str
    x: float
    y: float
    count: int = 1  # c, after the survey


@dataclass
class Record:
    """What the run did, for the caller and the tests."""
    states: list[str] = field(default_factory=list)
    finds: list[Find] = field(default_factory=list)
    fixes: list[tuple[Pose, Pose, str]] = field(default_factory=list)  # (dead reckoning, fix, source)
    localisation_failures: int = 0
    trips: int = 0
    motions_lost: int = 0
    decisions: list[str] = field(default_factory=list)


# What the controller is plugged into. The real parts (host.robot.link.Link, the camera sources,
# the detectors, host.robot.nest_client.NestClient) satisfy these, and so must any fake a test
# plugs in instead.

@runtime_checkable
class RobotLink(Protocol):
    """The firmware over the serial link (host.robot.link.Link)."""

    def move(self, command: str, *args, timeout: float = 30.0) -> "Event":
        """Runs a motion (DRIVE cm, TURN degrees) to its end: the !DONE or !STOPPED event.
        Raises MotionLost when the board reset or the link was reopened meanwhile."""

    def stop(self) -> bool:
        """Motors off; True when the firmware confirmed it."""

    def heading(self) -> float:
        """The compass heading, degrees."""

    def range_cm(self) -> float:
        """The ultrasonic ranger's distance ahead, cm."""


@runtime_checkable
class FrameSource(Protocol):
    """A camera (host.robot.camera): the next frame, BGR; CameraError when it gives none."""

    def read(self) -> np.ndarray: ...


@runtime_checkable
class TagDetector(Protocol):
    """Reads the floor's tags in a down-camera frame (host.robot.tags.make_detector)."""

    def detect(self, image: np.ndarray) -> list["Tag"]: ...


@runtime_checkable
class BeaconFinder(Protocol):
    """Finds the nest's beacon in a front-camera frame (host.robot.beacon.BeaconDetector)."""

    def detect(self, image: np.ndarray) -> "BeaconSighting | None": ...


@runtime_checkable
class NestServer(Protocol):
    """The nest server as the robot sees it (host.robot.nest_client.NestClient): writes are
    queued and flushed, so only claim and pheromone_choice wait for an answer."""

    def claim(self, tag: str, x_m: float, y_m: float) -> "ClaimResult | None":
        """Reports a tag read at (x, y) m: the outcome, or None when it is queued."""

    def lay_pheromone(self, x_m: float, y_m: float, count: int) -> None: ...

    def pheromone_choice(self) -> dict | None:
        """A waypoint chosen by the server, or None; NestUnavailable when it cannot be asked."""

    def pose(self, t: float, x_m: float, y_m: float, heading_deg: float, state: str) -> None: ...

    def event(self, t: float, kind: str, data: dict | None = None) -> None: ...

    def flush(self, force: bool = False) -> int:
        """Delivers what is queued; never raises NestUnavailable."""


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
    """

    def __init__(self, link: RobotLink, down_camera: FrameSource, front_camera: FrameSource,
                 tag_detector: TagDetector, beacon_detector: BeaconFinder, params: dict,
                 rng: np.random.Generator, nest: NestServer | None = None,
                 geometry: RobotGeometry = RobotGeometry(),
                 settings: Settings = Settings(), clock: Callable[[], float] = time.monotonic,
                 start_pose: Pose = Pose(0.0, 0.0, 0.0)):
        self.link = link
        self.down_camera = down_camera
        self.front_camera = front_camera
        self.tags = tag_detector
        self.beacon = beacon_detector
        self.p = {name: float(params[name]) for name in NAMES}
        self.rng = rng
        self.nest = nest
        self.geometry = geometry
        self.settings = settings
        self.clock = clock
        self.pose = start_pose
        self.record = Record()
        self.state = "idle"
        self.known_tags: set[str] = set()  # read by this robot, or known to be read by another
        self._last_flush = -math.inf
        self._t0 = clock()
        self._next = None  # the next trip's (target, informed), once decided at the nest
        self._down_size = (640, 480)
        self._fence = settings.fence_cm * (1.0 - settings.fence_margin)

    # ------------------------------------------------------------------ bookkeeping

    def _t(self) -> float:
        return self.clock() - self._t0

    @property
    def elapsed(self) -> float:
        """Seconds of the robot's clock since the controller started."""
        return self._t()

    def _enter(self, state: str) -> None:
        self.state = state
        self.record.states.append(state)
        self._telemetry_pose()

    def _telemetry_pose(self) -> None:
        if self.nest is not None:
            x, y = self.pose.metres
            self.nest.pose(self._t(), x, y, self.pose.heading, self.state)
            self._maybe_flush()

    def _event(self, kind: str, data: dict | None = None) -> None:
        if self.nest is not None:
            self.nest.event(self._t(), kind, data or {})

    def _maybe_flush(self, force: bool = False) -> None:
        now = self._t()
        if self.nest is not None and (force or now - self._last_flush >= self.settings.flush_every_s):
            self._last_flush = now
            self.nest.flush(force=force)

    # ------------------------------------------------------------------ motion, with the pose

    def _turn(self, degrees: float) -> None:
        if abs(degrees) < 0.5:
            return
        event = self._motion("TURN", round(max(-360.0, min(360.0, degrees)), 1))
        if event is not None and "heading" in event.fields:
            self.pose = self.pose.turned_to(float(event.fields["heading"]))
        elif event is not None:
            self.pose = self.pose.turned_to(self.pose.heading + degrees)

    def _face(self, heading: float) -> None:
        self._turn(turn_between(self.pose.heading, heading))

    def _drive(self, cm: float) -> tuple[float, bool]:
        """Drives straight ahead; returns (cm driven, stopped by an obstacle)."""
        driven, blocked = 0.0, False
        while cm - driven >= 1.0 and not blocked:
            chunk = round(min(MAX_DRIVE_CM, cm - driven), 1)
            event = self._motion("DRIVE", chunk)
            if event is None:
                break
            done = float(event.fields.get("cm", chunk if event.name == "DONE" else 0.0))
            self.pose = self.pose.advanced(done)
            driven += done
            if event.name == "STOPPED":
                blocked = event.fields.get("reason") == "obstacle"
                if not blocked:
                    break
        return driven, blocked

    def _motion(self, command: str, value: float):
        """One motion, done again once if the link lost it (the link has reconnected and
        stopped the motors by then)."""
        for attempt in range(2):
            try:
                return self.link.move(command, value, timeout=max(30.0, abs(value) / SPEED_CM_S * 3 + 10))
            except MotionLost as exc:
                self.record.motions_lost += 1
                self._event("error", {"what": "motion lost", "detail": str(exc)})
                log.warning("%s; doing it again", exc)
        return None

    def _look_down(self) -> list:
        try:
            frame = self.down_camera.read()
        except CameraError:
            self.link.stop()
            raise
        self._down_size = frame.shape[1], frame.shape[0]
        return self.tags.detect(frame)

    def _look_ahead(self):
        try:
            frame = self.front_camera.read()
        except CameraError:
            self.link.stop()
            raise
        return self.beacon.detect(frame)

    def _tag_floor_position(self, tag) -> tuple[float, float]:
        """Where a tag seen by the down camera lies: image up is the robot's forward."""
        g = self.geometry
        cx, cy = tag.center
        w, h_px = self._down_size
        forward = g.down_offset_cm + (h_px / 2.0 - cy) / g.down_px_per_cm
        right = (cx - w / 2.0) / g.down_px_per_cm
        h = math.radians(self.pose.heading)
        return (self.pose.x + forward * math.sin(h) + right * math.cos(h),
                self.pose.y + forward * math.cos(h) - right * math.sin(h))

    # ------------------------------------------------------------------ the CPFA

    def run(self, max_trips: int | None = None, max_seconds: float | None = None) -> Record:
        """Forages until the record holds max_trips trips or the robot's clock reaches
        max_seconds; a later call goes on where this one stopped."""
        try:
            if self._next is None:
                self._enter("at_nest")
                self._next = self._first_trip()
            while (max_trips is None or self.record.trips < max_trips) and \
                    (max_seconds is None or self._t() < max_seconds):
                find = self._trip(*self._next)
                self.record.trips += 1
                self._next = self._at_nest(find)
        except (CameraError, FirmwareError):
            self.link.stop()
            self._event("error", {"what": "run ended"})
            raise
        finally:
            self._enter("idle")
            self._maybe_flush(force=True)
        return self.record

    def _first_trip(self):
        # Travel toward a uniformly random point on the edge: a random heading from the nest.
        return self.rng.uniform(0.0, 360.0), None

    def _trip(self, target, informed: str | None) -> Find | None:
        """Travel, search, maybe find and survey, return to the nest; the find or None."""
        self._enter("travel")
        if informed is None:
            self._travel_uninformed(float(target))  # at the fence it searches anyway
            find = self._search(informed=False)
        else:
            x, y = target
            self._face(self.pose.bearing_to(x, y))
            self._drive_within_fence(self.pose.distance_to(x, y))
            find = self._search(informed=True)
        self._return()
        return find

    def _drive_within_fence(self, cm: float) -> bool:
        """Drives up to cm, never past the fence; True when the fence cut the leg short."""
        room = distance_to_fence(self.pose, self.pose.heading, self._fence)
        driven, blocked = self._drive(min(cm, room))
        if blocked:
            self._avoid()
        return room < cm

    def _travel_uninformed(self, heading: float) -> bool:
        self._face(heading)
        p_s = self.p["probability_switch_to_search"]
        ticks = self.rng.geometric(p_s) if p_s > 0 else 10 ** 6
        return self._drive_within_fence(ticks * SEARCH_STEP_CM)

    def _search(self, informed: bool) -> Find | None:
        self._enter("search")
        omega = self.p["uninformed_search_variation"]
        steps = 0
        while True:
            if self.rng.uniform() < self.p["probability_return_to_nest"]:
                return None
            sigma = decisions.informed_sigma(omega, self.p["rate_informed_search_decay"], steps) if informed else omega
            turn = math.degrees(decisions.clip_turn(self.rng.normal(0.0, sigma) if sigma > 0 else 0.0))
            heading = self.pose.heading + turn
            for _ in range(20):  # a step that would cross the fence is drawn again, at random
                if distance_to_fence(self.pose, heading, self._fence) >= SEARCH_STEP_CM:
                    break
                heading = self.rng.uniform(0.0, 360.0)
            else:
                heading = self.pose.bearing_to(0.0, 0.0)
            self._face(heading)
            _, blocked = self._drive(SEARCH_STEP_CM)
            steps += 1
            self._telemetry_pose()  # the dashboard draws the walk step by step
            if blocked:
                self._avoid()
                self._enter("search")
            for tag in self._look_down():
                find = self._found(tag)
                if find is not None:
                    return find

    def _found(self, tag) -> Find | None:
        if tag.tag_id is None:
            return None  # a code of another scheme on the floor is not a resource
        key = str(tag.tag_id)
        if key in self.known_tags:
            return None
        self.known_tags.add(key)
        x, y = self._tag_floor_position(tag)
        outcome = self.nest.claim(tag.payload, x / 100.0, y / 100.0) if self.nest is not None else None
        if outcome is not None and not outcome.granted:
            self._event("note", {"what": "tag already read", "tag": tag.payload, "by": outcome.robot})
            return None  # another robot read it first: not a find, search on
        find = Find(tag.payload, x, y)
        find.count = 1 + self._survey(key)
        self._event("find", {"tag": tag.payload, "count": find.count, "queued": outcome is None})
        self.record.finds.append(find)
        return find

    def _survey(self, found_key: str) -> int:
        """Rotates 36 × 10° in place counting the other tags in view; the robot ends as it began."""
        self._enter("survey")
        seen: set[str] = set()
        for _ in range(SURVEY_STEPS):
            self._turn(SURVEY_STEP_DEG)
            for tag in self._look_down():
                key = str(tag.tag_id)
                if tag.tag_id is not None and key != found_key and key not in self.known_tags:
                    seen.add(key)  # (a tag already read is gone, as a collected resource is)
        self.last_survey = seen  # which tags, for the calibration's neighbour detection
        return len(seen)

    def _avoid(self) -> None:
        """Spec §6: rotate until clear, drive 30 cm; the next leg re-aligns."""
        self._enter("avoid")
        self._event("obstacle", {"x": self.pose.x / 100.0, "y": self.pose.y / 100.0})
        for _ in range(8):
            self._turn(45.0)
            if self.link.range_cm() > OBSTACLE_CLEAR_CM:
                break
        self._drive(min(30.0, distance_to_fence(self.pose, self.pose.heading, self._fence)))

    def _return(self) -> None:
        self._enter("return")
        for _ in range(self.settings.localise_rounds):
            d = self.pose.distance_to_nest
            if d > NEST_CM:
                self._face(self.pose.bearing_to(0.0, 0.0))
                _, blocked = self._drive(d - NEST_CM)
                if blocked and self.pose.distance_to_nest > 2 * NEST_CM:
                    self._avoid()
                    self._enter("return")
                    continue
            if not self._localise():
                return
            if self.pose.distance_to_nest <= NEST_CM + 10.0:
                return

    def _localise(self) -> bool:
        """Centres the beacon, reads compass and ranger: a fix. False after a bounded search
        spin found no beacon (logged; the dead-reckoning pose stands)."""
        s = self.settings
        self._face(self.pose.bearing_to(0.0, 0.0))
        sighting = self._look_ahead()
        turns = 0
        while sighting is None and turns < s.beacon_search_turns:
            self._turn(s.beacon_search_turn_deg)
            turns += 1
            sighting = self._look_ahead()
        if sighting is None:
            self.record.localisation_failures += 1
            self._event("error", {"what": "beacon lost at the nest", "turns": turns})
            log.error("beacon not found after a %d° search spin; going on by dead reckoning",
                      int(turns * s.beacon_search_turn_deg))
            return False
        for _ in range(s.centre_attempts):
            if abs(sighting.bearing_deg) <= s.centre_tolerance_deg:
                break
            self._turn(sighting.bearing_deg)
            sighting = self._look_ahead() or sighting
        heading = self.link.heading()
        range_cm = self.link.range_cm()
        fix = nest_fix(heading, range_cm, sighting.distance_cm, self.geometry.robot_radius_cm)
        if fix is None:
            return False
        before = self.pose
        self.pose, source = fix
        self.record.fixes.append((before, self.pose, source))
        self._telemetry_pose()
        return True

    def _at_nest(self, find: Find | None):
        """Delivery and the nest decisions (spec §2.6); returns the next trip's target."""
        self._enter("at_nest")
        if find is not None:
            self._event("deliver", {"tag": find.tag, "count": find.count})
            if decisions.lays_pheromone(float(find.count), self.p["rate_laying_pheromone"], self.rng.uniform()):
                if self.nest is not None:
                    self.nest.lay_pheromone(find.x / 100.0, find.y / 100.0, find.count)
                self._event("pheromone_laid", {"x": find.x / 100.0, "y": find.y / 100.0, "count": find.count})
        waypoint = None
        if self.nest is not None:
            try:
                waypoint = self.nest.pheromone_choice()
            except NestUnavailable:
                waypoint = None  # on site fidelity alone until the nest answers again
        choice = decisions.nest_decision(find is not None, float(find.count if find else 0),
                                         self.p["rate_site_fidelity"], waypoint is not None, self.rng.uniform(),
                                         self.settings.fidelity_draw_without_find)
        self._maybe_flush(force=True)
        if choice == decisions.GO_SITE_FIDELITY:
            self.record.decisions.append("site_fidelity")
            self._event("site_fidelity", {"x": find.x / 100.0, "y": find.y / 100.0})
            return (find.x, find.y), "site_fidelity"
        if choice == decisions.GO_PHEROMONE:
            self.record.decisions.append("pheromone")
            self._event("pheromone_followed", {"id": waypoint["id"]})
            return (waypoint["x"] * 100.0, waypoint["y"] * 100.0), "pheromone"
        self.record.decisions.append("uninformed")
        self._event("uninformed", {})
        return self.rng.uniform(0.0, 360.0), None
