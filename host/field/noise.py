"""A virtual robot's noise: how far its wheels and compass and its down camera are from perfect.

The field's bodies and down cameras read it (host.field.world); the robot app never sees it,
just as a real robot's app cannot see its own wheel slip. Defaults are the stand-in body's
(3 % scale error, 2° between the compass and the direction the chassis drives), with no random
part and a camera that reads every tag it renders, so a trial without a noise file is the
trial the field always ran.

Random parts are Ornstein–Uhlenbeck processes in the distance driven (correlated over
`correlation_cm`): a chassis' slip and a compass' disturbance change over a metre, not from
one 50 ms step to the next (independent draws per step would average away).

The camera's detection probability is drawn once per encounter: when a tag comes into view it
is readable with that probability until it leaves the view (glare, an angle, a worn print last
as long as the robot stays over the tag), so a pass over a tag is detected with that
probability times the rate the decoder reads a clean tag.

A noise file (TOML) holds any of these fields:

    wheel_scale_error = 0.03        # the chassis covers (1 + this) of what it reports
    wheel_slip_sd = 0.0             # sd of the random part of that fraction
    compass_bias_deg = 2.0          # degrees between the compass heading and the driven direction
    compass_noise_sd_deg = 0.0      # sd of the random part of that angle
    correlation_cm = 100.0          # how far the random parts stay correlated
    detection_probability = 1.0     # a tag coming into the down camera's view is readable
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from host.robot.virtual import DownView
from host.robot.virtual_firmware import Body
from harvester_common.errors import UserError

# Bounds keep a noise file physical: a robot that drives backwards or a compass off by more
# than a quarter turn is a broken robot, not a noisy one.
BOUNDS = {
    "wheel_scale_error": (-0.5, 0.5),
    "wheel_slip_sd": (0.0, 0.5),
    "compass_bias_deg": (-90.0, 90.0),
    "compass_noise_sd_deg": (0.0, 45.0),
    "correlation_cm": (1.0, 10_000.0),
    "detection_probability": (0.0, 1.0),
}


@dataclass(frozen=True)
class RobotNoise:
    wheel_scale_error: float = 0.03
    wheel_slip_sd: float = 0.0
    compass_bias_deg: float = 2.0
    compass_noise_sd_deg: float = 0.0
    correlation_cm: float = 100.0
    detection_probability: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            lo, hi = BOUNDS[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise UserError(f"robot noise: {f.name} must be a number in [{lo:g}, {hi:g}], got {v!r}")

    def scaled(self, motion: float = 1.0, detection: float = 1.0) -> "RobotNoise":
        """The wheels' and compass' errors times `motion`, the detection probability times `detection`."""
        return replace(self, wheel_scale_error=self.wheel_scale_error * motion,
                       wheel_slip_sd=self.wheel_slip_sd * motion, compass_bias_deg=self.compass_bias_deg * motion,
                       compass_noise_sd_deg=self.compass_noise_sd_deg * motion,
                       detection_probability=self.detection_probability * detection)

    def to_json(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


DEFAULT_NOISE = RobotNoise()


def parse_noise(data: object, where: str) -> RobotNoise:
    if not isinstance(data, dict):
        raise UserError(f"{where}: the top level must be a table")
    known = {f.name for f in fields(RobotNoise)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise UserError(f"{where}: unknown field(s) {', '.join(map(str, unknown))} (known: {', '.join(sorted(known))})")
    try:
        return RobotNoise(**data)
    except UserError as exc:
        raise UserError(f"{where}: {str(exc).removeprefix('robot noise: ')}") from None


def load_noise(path: Path) -> RobotNoise:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{path}: no such robot-noise file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: cannot read the robot noise ({exc})") from None
    return parse_noise(data, str(path))


class NoisyBody(Body):
    """The stand-in body with random wheel slip and compass disturbance on top of its biases."""

    def __init__(self, *args, noise: RobotNoise = DEFAULT_NOISE, rng: np.random.Generator | None = None, **kw):
        super().__init__(*args, scale_error=noise.wheel_scale_error, heading_bias=noise.compass_bias_deg, **kw)
        self.noise = noise
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.slip = 0.0  # the random parts, now
        self.compass = 0.0
        self._random = noise.wheel_slip_sd > 0 or noise.compass_noise_sd_deg > 0
        if self._random:  # start from the stationary distribution
            self.slip = self.rng.normal(0.0, noise.wheel_slip_sd)
            self.compass = self.rng.normal(0.0, noise.compass_noise_sd_deg)

    def advance(self, cm: float) -> None:
        if self._random and cm > 0:
            n = self.noise
            keep = math.exp(-cm / n.correlation_cm)
            fresh = math.sqrt(1.0 - keep * keep)
            z = self.rng.normal(size=2)
            self.slip = keep * self.slip + fresh * n.wheel_slip_sd * z[0]
            self.compass = keep * self.compass + fresh * n.compass_noise_sd_deg * z[1]
        h = math.radians(self.heading + self.heading_bias + self.compass)
        actual = cm * (1.0 + self.scale_error + self.slip)
        self.x += actual * math.sin(h)
        self.y += actual * math.cos(h)
        self.farthest = max(self.farthest, math.hypot(self.x, self.y))
        self.trail.append((self.x, self.y))


class _Hidden:
    """The world as one frame shows it: the tags unreadable in this encounter left out."""

    def __init__(self, world, hidden: set[int]):
        self.beacon_lit = world.beacon_lit
        self.tags = {k: v for k, v in world.tags.items() if k not in hidden}


class NoisyDownView(DownView):
    """The down camera with a detection probability per encounter with a tag."""

    def __init__(self, world, body, geometry, rng: np.random.Generator, detection_probability: float,
                 noise_rng: np.random.Generator):
        super().__init__(world, body, geometry, rng)
        self.p = detection_probability
        self.noise_rng = noise_rng
        self._readable: dict[int, bool] = {}  # the tags in view at the last frame

    def in_view(self) -> set[int]:
        """Tags that lie (wholly) in the camera's patch now: DownView's own test."""
        return {tag_id for tag_id, *_ in self.in_patch()}

    def render(self) -> np.ndarray:
        if self.p >= 1.0:
            return super().render()
        now = self.in_view()
        self._readable = {t: self._readable[t] if t in self._readable else bool(self.noise_rng.uniform() < self.p)
                          for t in sorted(now)}
        hidden = {t for t, ok in self._readable.items() if not ok}
        world = self.world
        self.world = _Hidden(world, hidden)
        try:
            return super().render()
        finally:
            self.world = world
