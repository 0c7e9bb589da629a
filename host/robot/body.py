"""The robot's body as the host sees it: the firmware's motions with the pose they move, the two
cameras and their detectors, the fix at the nest, and the bookkeeping every behaviour shares
(the state, the run's record, the telemetry to the nest). No decision is taken here: the CPFA
(host.robot.controller) and the calibration protocol (host.calibration.rounds) are two
policies over the same RobotBody, so what calibration measures is the body that forages.

Failures stay where they happen: a camera that gives no frame stops the motors and raises
CameraError; a motion the link lost (board reset, link reopened) is done again once; a beacon
not found at the nest ends in a bounded spin and a logged failure, the dead-reckoning pose
standing.
"""

from __future__ import annotations

import contextlib
import logging
import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Protocol, runtime_checkable

import numpy as np

from harvester_common.units import FENCE_CM, SPEED_CM_S

from . import board
from .camera import BareFloorFrame, CameraError
from .link import MotionLost
from .localisation import Pose, distance_to_fence, nest_fix, ranger_blocked, turn_between
from .tags import tag_candidates

if TYPE_CHECKING:
    from .beacon import BeaconSighting
    from .nest_client import ClaimResult
    from .protocol import Event
    from .tags import Tag

log = logging.getLogger(__name__)

SURVEY_STEPS, SURVEY_STEP_DEG = 36, 10.0
NEST_CM = 50.0  # a returning robot stops within this of the beacon
MAX_DRIVE_CM = float(board.value("DRIVE_MAX_CM"))  # the firmware's longest DRIVE
OBSTACLE_CLEAR_CM = 30.0
MOTOR_PWM_MAX = int(board.value("MOTOR_PWM_MAX"))
# Aligning on a tag (paper §3.4): at most this many moves, each a turn (when the square is this
# many degrees off) and a drive forward or back; aligned when the square's centre is this close to
# the view's. A square passed over (aligned on, not read) is not aligned on again within this.
ALIGN_MOVES = 4
ALIGN_TURN_MIN_DEG = 2.0
ALIGNED_CM = 0.6
PASSED_OVER_CM = 8.0
TAG_HALF_CM = 1.2  # half a printed tag with its quiet zone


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
    fidelity_draw_without_find: bool = False  # the CPFA's: spec §2.6's alternative reading (iAnt-Sim)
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
    queued: bool = False  # the claim waits in the outbox (the nest did not answer)


@dataclass
class SearchLook:
    """What a searching robot's look down gave: the tags it read (not known before), and whether it
    aligned on a tag's square to get them (or failed to read one it aligned on)."""
    tags: list
    aligned: bool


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


# What the body is plugged into. The real parts (host.robot.link.Link, the camera sources, the
# detectors, host.robot.nest_client.NestClient) satisfy these, and so must any fake a test plugs
# in instead.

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


class RobotBody:
    """One robot's sensors and motions, with the pose estimate they keep up to date.

    Args:
        link: the firmware, over the serial link.
        down_camera: the camera looking at the floor ahead, for tags.
        front_camera: the camera looking ahead, for the nest's beacon.
        tag_detector: reads tags in down-camera frames.
        beacon_detector: finds the beacon in front-camera frames (its calibration gives the
            distance).
        nest: the nest server, for telemetry and events; None sends nothing.
        geometry: where the sensors sit on the robot.
        settings: the fence, the localisation tolerances and the telemetry period.
        clock: seconds, monotonic: the wall clock on a robot, the simulated body's on a virtual
            one. Telemetry times count from the body's creation.
        start_pose: where the robot stands at the start (cm from the beacon, heading in
            degrees).

    Attributes a policy reads: pose (the estimate, cm from the beacon), state (the name the
    nest shows), record (what the run did), known_tags (tag keys read by this robot or known
    to be read by another: a survey does not count them), last_survey (the keys the last
    survey saw).
    """

    def __init__(self, link: RobotLink, down_camera: FrameSource, front_camera: FrameSource,
                 tag_detector: TagDetector, beacon_detector: BeaconFinder, nest: NestServer | None = None,
                 geometry: RobotGeometry = RobotGeometry(), settings: Settings = Settings(),
                 clock: Callable[[], float] = time.monotonic, start_pose: Pose = Pose(0.0, 0.0, 0.0)):
        self.link = link
        self.down_camera = down_camera
        self.front_camera = front_camera
        self.tags = tag_detector
        self.beacon = beacon_detector
        self.nest = nest
        self.geometry = geometry
        self.settings = settings
        self.clock = clock
        self.pose = start_pose
        self.record = Record()
        self.state = "idle"
        self.known_tags: set[str] = set()
        self.last_survey: set[str] = set()
        self._last_flush = -math.inf
        self._t0 = clock()
        self._down_size = (640, 480)  # of the last down-camera frame, for tag_floor_position
        self._last_frame: np.ndarray | None = None  # and the frame itself, with what it read
        self._last_tags: list = []
        self._passed_over: list[tuple[float, float]] = []  # squares aligned on and not read, this search
        self._fence = settings.fence_cm * (1.0 - settings.fence_margin)

    # ------------------------------------------------------------------ bookkeeping

    @property
    def elapsed(self) -> float:
        """Seconds of the robot's clock since the body was created."""
        return self.clock() - self._t0

    def enter(self, state: str) -> None:
        """Takes up a state: recorded, and the pose sent to the nest with it."""
        self.state = state
        self.record.states.append(state)
        self.telemetry_pose()

    def telemetry_pose(self) -> None:
        """Sends the pose and state to the nest (queued; flushed at most every flush_every_s)."""
        if self.nest is not None:
            x, y = self.pose.metres
            self.nest.pose(self.elapsed, x, y, self.pose.heading, self.state)
            self.flush()

    def event(self, kind: str, data: dict | None = None) -> None:
        """Queues an event for the nest, stamped with the robot's clock."""
        if self.nest is not None:
            self.nest.event(self.elapsed, kind, data or {})

    def together(self):
        """A block whose records for the nest are queued as one (the nest client's outbox writes them in
        one transaction): for those the robot makes at one moment, never around a motion."""
        group = getattr(self.nest, "together", None)
        return group() if group is not None else contextlib.nullcontext()

    def flush(self, force: bool = False) -> None:
        """Delivers what is queued for the nest: when forced, or flush_every_s after the last."""
        now = self.elapsed
        if self.nest is not None and (force or now - self._last_flush >= self.settings.flush_every_s):
            self._last_flush = now
            self.nest.flush(force=force)

    # ------------------------------------------------------------------ motion, with the pose

    def stop(self) -> None:
        """Motors off."""
        self.link.stop()

    def room_to_fence(self, heading: float | None = None) -> float:
        """cm the robot may drive along heading (default: the one it faces) before the fence,
        the fence less its margin for the drift of dead reckoning."""
        return distance_to_fence(self.pose, self.pose.heading if heading is None else heading, self._fence)

    def turn(self, degrees: float) -> None:
        """Turns in place by degrees (clockwise positive; under 0.5° is no turn); the pose
        takes the compass heading the firmware reports, else the commanded turn."""
        if abs(degrees) < 0.5:
            return
        event = self._motion("TURN", round(max(-360.0, min(360.0, degrees)), 1))
        if event is not None and "heading" in event.fields:
            self.pose = self.pose.turned_to(float(event.fields["heading"]))
        elif event is not None:
            self.pose = self.pose.turned_to(self.pose.heading + degrees)

    def face(self, heading: float) -> None:
        """Turns the shorter way to a heading, degrees."""
        self.turn(turn_between(self.pose.heading, heading))

    def drive(self, cm: float) -> tuple[float, bool]:
        """Drives straight ahead, in the firmware's longest DRIVEs; returns (cm driven, stopped
        by an obstacle)."""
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

    def drive_within_fence(self, cm: float) -> bool:
        """Drives up to cm, never past the fence, avoiding an obstacle met on the way; True
        when the fence cut the leg short."""
        room = self.room_to_fence()
        driven, blocked = self.drive(min(cm, room))
        if blocked:
            self.avoid()
        return room < cm

    def avoid(self) -> None:
        """Spec §6: rotate until clear, drive 30 cm; the next leg re-aligns."""
        with self.together():
            self.enter("avoid")
            self.event("obstacle", {"x": self.pose.x / 100.0, "y": self.pose.y / 100.0})
        for _ in range(8):
            self.turn(45.0)
            if self.link.range_cm() > OBSTACLE_CLEAR_CM:
                break
        self.drive(min(30.0, self.room_to_fence()))

    def _motion(self, command: str, value: float):
        """One motion, done again once if the link lost it (the link has reconnected and
        stopped the motors by then); None when lost twice."""
        for attempt in range(2):
            try:
                return self.link.move(command, value, timeout=max(30.0, abs(value) / SPEED_CM_S * 3 + 10))
            except MotionLost as exc:
                self.record.motions_lost += 1
                self.event("error", {"what": "motion lost", "detail": str(exc)})
                log.warning("%s; doing it again", exc)
        return None

    # ------------------------------------------------------------------ the cameras

    def look_down(self) -> list:
        """The tags the down camera reads now (CameraError stops the motors first)."""
        try:
            frame = self.down_camera.read()
        except CameraError:
            self.link.stop()
            raise
        self._down_size = frame.shape[1], frame.shape[0]
        if isinstance(frame, BareFloorFrame) and not frame.decode:
            # A simulated camera's bare floor: nothing to read, no paper to align on (_candidate).
            self._last_frame, self._last_tags = None, []
            return []
        self._last_frame = frame
        self._last_tags = self.tags.detect(frame)
        if isinstance(frame, BareFloorFrame):
            frame.reads(self._last_tags)  # a bare frame sampled for the decoder: a read is a false one
        return self._last_tags

    def look_ahead(self) -> "BeaconSighting | None":
        """The beacon as the front camera sees it now, or None (CameraError stops the motors
        first)."""
        try:
            frame = self.front_camera.read()
        except CameraError:
            self.link.stop()
            raise
        return self.beacon.detect(frame)

    def back(self, cm: float) -> None:
        """Drives straight backwards, timed (MOTORS at full reverse: the firmware's DRIVE goes only
        forward); the pose moves back by the distance the time gives at full speed."""
        ms = int(round(abs(cm) / SPEED_CM_S * 1000.0))
        if ms < 1:
            return
        for _ in range(2):
            try:
                event = self.link.move("MOTORS", -MOTOR_PWM_MAX, -MOTOR_PWM_MAX, ms, timeout=ms / 1000.0 * 3 + 10)
                break
            except MotionLost as exc:
                self.record.motions_lost += 1
                self.event("error", {"what": "motion lost", "detail": str(exc)})
        else:
            return
        done_ms = float(event.fields.get("ms", ms)) if event.name == "STOPPED" else ms
        self.pose = self.pose.advanced(-min(ms, done_ms) / 1000.0 * SPEED_CM_S)

    def search_look(self) -> "SearchLook":
        """A searching robot's look down (paper §3.4): the tags it reads; when it reads none but sees
        a tag's printed square, it aligns on it (small turns, forward and back moves to centre it
        in the down camera, at most ALIGN_MOVES) and looks again. A square it aligned on and could
        not read is passed over for the rest of the search (SearchLook.aligned tells)."""
        tags = self._new_tags(self.look_down())
        if tags:
            return SearchLook(tags, False)
        candidate = self._candidate()
        if candidate is None:
            return SearchLook([], False)
        for _ in range(ALIGN_MOVES):
            right, ahead = self._candidate_offset(candidate)
            bearing = math.degrees(math.atan2(right, ahead))
            if abs(bearing) >= ALIGN_TURN_MIN_DEG:
                self.turn(bearing)
            move = math.hypot(right, ahead) - self.geometry.down_offset_cm
            if move >= 1.0:
                self.drive(move)
            elif move <= -1.0:
                self.back(-move)
            tags = self._new_tags(self.look_down())
            if tags:
                return SearchLook(tags, True)
            candidate = self._candidate()
            if candidate is None or max(map(abs, self._candidate_offset(candidate, from_centre=True))) < ALIGNED_CM:
                break
        under = self.pose.advanced(self.geometry.down_offset_cm)  # the floor under the camera
        self._passed_over.append((under.x, under.y))
        return SearchLook([], True)

    def forget_passed_over(self) -> None:
        """A new search: squares aligned on in an earlier one may be read this time."""
        self._passed_over.clear()

    def _new_tags(self, tags) -> list:
        return [t for t in tags if t.tag_id is not None and str(t.tag_id) not in self.known_tags]

    def _candidate_offset(self, c, from_centre: bool = False) -> tuple[float, float]:
        """(cm right, cm ahead) of a candidate: from the robot's centre, or from the view's centre.
        A square cut by the frame has its centre further out than the part in view: half a tag more."""
        g = self.geometry
        w, h = self._down_size
        right = (c.center[0] - w / 2.0) / g.down_px_per_cm
        ahead = (h / 2.0 - c.center[1]) / g.down_px_per_cm
        if c.at_edge:
            norm = math.hypot(right, ahead) or 1.0
            right, ahead = right + TAG_HALF_CM * right / norm, ahead + TAG_HALF_CM * ahead / norm
        return (right, ahead) if from_centre else (right, ahead + g.down_offset_cm)

    def _candidate(self):
        """The largest printed square of the last frame that is not a tag just read or a square
        already passed over."""
        if self._last_frame is None:
            return None
        read = [t.center for t in self._last_tags]
        for c in tag_candidates(self._last_frame):
            if any(math.dist(c.center, p) < 1.5 * TAG_HALF_CM * self.geometry.down_px_per_cm for p in read):
                continue
            right, ahead = self._candidate_offset(c)
            h = math.radians(self.pose.heading)
            at = (self.pose.x + ahead * math.sin(h) + right * math.cos(h),
                  self.pose.y + ahead * math.cos(h) - right * math.sin(h))
            if any(math.dist(at, p) < PASSED_OVER_CM for p in self._passed_over):
                continue
            return c
        return None

    def tag_floor_position(self, tag) -> tuple[float, float]:
        """Where a tag of the last down-camera frame lies, cm from the beacon, by the pose:
        image up is the robot's forward."""
        g = self.geometry
        cx, cy = tag.center
        w, h_px = self._down_size
        forward = g.down_offset_cm + (h_px / 2.0 - cy) / g.down_px_per_cm
        right = (cx - w / 2.0) / g.down_px_per_cm
        h = math.radians(self.pose.heading)
        return (self.pose.x + forward * math.sin(h) + right * math.cos(h),
                self.pose.y + forward * math.cos(h) - right * math.sin(h))

    def survey(self, found_key: str) -> set[str]:
        """Rotates 36 × 10° in place, the robot ending as it began; the keys of the other tags
        it saw, leaving out found_key and known_tags (a tag already read is gone, as a
        collected resource is). Also kept as last_survey."""
        self.enter("survey")
        seen: set[str] = set()
        for _ in range(SURVEY_STEPS):
            self.turn(SURVEY_STEP_DEG)
            for tag in self.look_down():
                key = str(tag.tag_id)
                if tag.tag_id is not None and key != found_key and key not in self.known_tags:
                    seen.add(key)
        self.last_survey = seen
        return seen

    # ------------------------------------------------------------------ the nest

    def return_to_nest(self) -> None:
        """Drives to within NEST_CM of the beacon by dead reckoning, then localises; closer
        again and another fix if needed (localise_rounds in all), around what blocks the way."""
        self.enter("return")
        for _ in range(self.settings.localise_rounds):
            d = self.pose.distance_to_nest
            if d > NEST_CM:
                self.face(self.pose.bearing_to(0.0, 0.0))
                _, blocked = self.drive(d - NEST_CM)
                if blocked and self.pose.distance_to_nest > 2 * NEST_CM:
                    self.avoid()
                    self.enter("return")
                    continue
            if not self.localise():
                return
            if self.pose.distance_to_nest <= NEST_CM + 10.0:
                return

    def localise(self) -> bool:
        """Centres the beacon, reads compass and ranger: a fix, recorded and sent. False after
        a bounded search spin found no beacon (logged; the dead-reckoning pose stands) or when
        the readings give no fix."""
        s = self.settings
        self.face(self.pose.bearing_to(0.0, 0.0))
        sighting = self.look_ahead()
        turns = 0
        while sighting is None and turns < s.beacon_search_turns:
            self.turn(s.beacon_search_turn_deg)
            turns += 1
            sighting = self.look_ahead()
        if sighting is None:
            self.record.localisation_failures += 1
            self.event("error", {"what": "beacon lost at the nest", "turns": turns})
            log.error("beacon not found after a %d° search spin; going on by dead reckoning",
                      int(turns * s.beacon_search_turn_deg))
            return False
        for _ in range(s.centre_attempts):
            if abs(sighting.bearing_deg) <= s.centre_tolerance_deg:
                break
            self.turn(sighting.bearing_deg)
            sighting = self.look_ahead() or sighting
        heading = self.link.heading()
        range_cm = self.link.range_cm()
        if ranger_blocked(range_cm, sighting.distance_cm):
            # Another robot stands between: the beacon's size gives the distance instead.
            self.event("note", {"what": "ranger blocked", "range_cm": round(range_cm, 1),
                                "beacon_cm": round(sighting.distance_cm, 1)})
            range_cm = None
        fix = nest_fix(heading, range_cm, sighting.distance_cm, self.geometry.robot_radius_cm)
        if fix is None:
            return False
        before = self.pose
        self.pose, source = fix
        self.record.fixes.append((before, self.pose, source))
        self.telemetry_pose()
        return True
