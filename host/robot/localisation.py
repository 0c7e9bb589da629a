"""Where the robot is: dead reckoning between fixes, and the fix at the nest (spec §6).

Frame: centimetres, the nest beacon's axis at (0, 0), x east, y north; headings are compass
degrees, 0 north (+y), clockwise. At the nest the robot turns until the beacon is centred in
the front camera, then reads its compass heading h and the ultrasonic range r to the beacon:
it stands at −(r + beacon radius + robot radius) along h. Beyond the ranger's 300 cm the
beacon's apparent size gives the distance instead (beacon.py's calibration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from harvester_common.units import BEACON_RADIUS_CM

from . import board

RANGER_MAX_CM = float(board.value("RANGE_MAX_CM"))  # the firmware's: nothing in range reads as this


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    heading: float  # compass degrees

    def advanced(self, cm: float, heading: float | None = None) -> "Pose":
        h = self.heading if heading is None else heading
        r = math.radians(h)
        return Pose(self.x + cm * math.sin(r), self.y + cm * math.cos(r), h % 360.0)

    def turned_to(self, heading: float) -> "Pose":
        return Pose(self.x, self.y, heading % 360.0)

    @property
    def distance_to_nest(self) -> float:
        return math.hypot(self.x, self.y)

    def bearing_to(self, x: float, y: float) -> float:
        """Compass heading from here towards (x, y)."""
        return math.degrees(math.atan2(x - self.x, y - self.y)) % 360.0

    def distance_to(self, x: float, y: float) -> float:
        return math.hypot(x - self.x, y - self.y)

    @property
    def metres(self) -> tuple[float, float]:
        return self.x / 100.0, self.y / 100.0


def turn_between(from_heading: float, to_heading: float) -> float:
    """The signed turn (degrees, clockwise positive, in [−180, 180)) from one heading to another."""
    return (to_heading - from_heading + 180.0) % 360.0 - 180.0


def nest_fix(heading: float, range_cm: float | None, vision_distance_cm: float | None,
             robot_radius_cm: float) -> tuple[Pose, str] | None:
    """The robot's pose when facing the centred beacon; None when neither sensor gave a distance.

    range_cm is the ultrasonic reading from the robot's front to the beacon's surface;
    vision_distance_cm is the camera's (at the front) distance to the beacon's axis."""
    if range_cm is not None and range_cm < RANGER_MAX_CM:
        d, source = range_cm + BEACON_RADIUS_CM + robot_radius_cm, "ranger"
    elif vision_distance_cm is not None:
        d, source = vision_distance_cm + robot_radius_cm, "beacon size"
    else:
        return None
    r = math.radians(heading)
    return Pose(-d * math.sin(r), -d * math.cos(r), heading % 360.0), source


RANGER_AGREES_CM, RANGER_AGREES_FRACTION = 20.0, 0.2


def ranger_blocked(range_cm: float | None, vision_distance_cm: float | None) -> bool:
    """Whether the ultrasound echo came from something nearer than the beacon (another robot in
    its cone): its distance falls short of the beacon's apparent size by more than the size's
    own error (RANGER_AGREES_CM, or RANGER_AGREES_FRACTION of the distance). Both are distances
    to the beacon's axis from the robot's front."""
    if range_cm is None or range_cm >= RANGER_MAX_CM or vision_distance_cm is None:
        return False
    d = range_cm + BEACON_RADIUS_CM
    return vision_distance_cm - d > max(RANGER_AGREES_CM, RANGER_AGREES_FRACTION * vision_distance_cm)


def distance_to_fence(pose: Pose, heading: float, fence_cm: float) -> float:
    """How far the robot can drive along heading before crossing the circle of radius fence_cm."""
    r = math.radians(heading)
    ux, uy = math.sin(r), math.cos(r)
    b = pose.x * ux + pose.y * uy
    c = pose.x ** 2 + pose.y ** 2 - fence_cm ** 2
    disc = b * b - c
    if disc < 0:
        return 0.0
    return max(0.0, -b + math.sqrt(disc))
