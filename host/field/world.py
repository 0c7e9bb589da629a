"""The shared floor of a virtual field trial: the plan's tags, the lit beacon at (0, 0), and every
robot's body. Each robot's ranger sees the beacon and the other robots; its cameras render the
floor and the beacon from its true pose (host.robot.virtual's views), so the app's own vision
reads the tags.

Tags stay on the floor when read, as the paper's QR codes do: that a tag was read is the nest's
to say (its read-once rule), for virtual and real robots alike.
"""

from __future__ import annotations

import math

import numpy as np

from harvester_common.units import ROBOT_RADIUS_CM as BODY_RADIUS_CM  # an iAnt's chassis, as the other robots' rangers see it
from host.robot.body import RobotGeometry
from host.robot.camera import SyntheticSource
from host.robot.controller import FIRMWARE_PARAM_KEYS
from host.robot.localisation import RANGER_MAX_CM
from host.robot.virtual import RANGER_CONE_DEG, World
from host.robot.virtual_firmware import Body, VirtualFirmware

from .clock import SimClock
from .physics import ErrorBody, ErrorDownView, ErrorFrontView, noisy_ranger
from .profile import IDEAL, RobotProfile
from .serialport import FieldPort

_CONE_RAD = math.radians(RANGER_CONE_DEG)


class Field(World):
    """Tags by id at (x, y, angle) in cm around the beacon, and the robots' bodies. pass_through:
    the rangers see the beacon only, so robots never meet (an ablation of the field's congestion)."""

    def __init__(self, tags: dict[int, tuple[float, float, float]], pass_through: bool = False):
        super().__init__(dict(tags))
        self.bodies: list[Body] = []
        self.pass_through = pass_through

    def ranger(self, body: Body, radius_cm: float) -> float:
        """The beacon's surface or the nearest other robot in the ranger's cone, else 300."""
        facing = body.facing  # a property of the body's errors: read once
        h = math.radians(facing)
        sin_h, cos_h = math.sin(h), math.cos(h)
        fx, fy = body.x + radius_cm * sin_h, body.y + radius_cm * cos_h
        best = self._beacon_range(fx, fy, facing)
        if self.pass_through:
            return best
        reach = RANGER_MAX_CM + BODY_RADIUS_CM
        for other in self.bodies:
            if other is body:
                continue
            dx, dy = other.x - fx, other.y - fy
            ahead = dx * sin_h + dy * cos_h  # along the heading
            if ahead <= 0.0 or ahead > reach:
                continue
            d = math.hypot(dx, dy)
            # the chassis is seen when any of it lies in the cone
            half_width = math.asin(min(1.0, BODY_RADIUS_CM / max(d, 1e-9)))
            if math.atan2(abs(dx * cos_h - dy * sin_h), ahead) <= _CONE_RAD + half_width:
                best = min(best, max(2.0, d - BODY_RADIUS_CM))
        return best


class FieldRobot:
    """One robot in the field: its body, the stand-in firmware behind its serial port, its cameras."""

    def __init__(self, name: str, field: Field, clock: SimClock, rng: np.random.Generator,
                 params: dict[str, float], params_hash: str, start: tuple[float, float, float],
                 geometry: RobotGeometry = RobotGeometry(), profile: RobotProfile = IDEAL,
                 noise_rng: np.random.Generator | None = None, standin: bool = True,
                 sample_rng: np.random.Generator | None = None, decode_every_frame: bool = False):
        x, y, heading = start
        self.name = name
        self.field = field
        self.geometry = geometry
        self.profile = profile
        # The error draws come from their own stream, so the robot's other draws (the camera's
        # grain) are the same whatever the profile.
        noise_rng = noise_rng if noise_rng is not None else np.random.default_rng(0)
        self.body: ErrorBody = ErrorBody(x=x, y=y, heading=heading, profile=profile, rng=noise_rng)
        self.constants = self.body.constants
        self.body.heading = (heading + self.body.compass_error) % 360.0  # set down facing `heading`
        self.body.range_fn = noisy_ranger(lambda body: field.ranger(body, geometry.robot_radius_cm),
                                          profile.ranger_noise_sd_cm, noise_rng)
        field.bodies.append(self.body)
        self.firmware = self.port = None  # with the emulated firmware, host.field.emulated moves the body
        if standin:
            firmware_params = {key: params[name] for key, name in FIRMWARE_PARAM_KEYS.items()}
            self.firmware = VirtualFirmware(self.body, firmware_params, params_hash)
            self.port = FieldPort(name, self.firmware, clock)
        # sample_rng: which bare frames the decoder reads all the same (host.robot.virtual.DownView)
        self.down_view = ErrorDownView(field, self.body, geometry, rng, profile, noise_rng, sample_rng=sample_rng,
                                       decode_every_frame=decode_every_frame)
        self.down = SyntheticSource(self.down_view.render, f"{name} down camera")
        front = ErrorFrontView(field, self.body, geometry, rng, size_noise_per_m=profile.beacon_size_noise_per_m,
                               noise_rng=noise_rng)
        self.front = SyntheticSource(front.render, f"{name} front camera")

    def close(self) -> None:
        if self.port is not None:
            self.port.close()
