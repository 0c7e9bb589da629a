"""A virtual robot's physical error: its wheels, its compass, its ranger, how its front camera sees the
beacon and how its down camera reads a tag. The robot app never sees any of it, just as a real
robot's app cannot see its own wheel slip; the field's bodies, rangers and cameras do.

A **profile** (a TOML file, or a named one from `host/field/profiles/`) describes a population of
robots: every robot of a trial draws its own constants from it (its wheel scale, its drive and
compass biases), each drive draws its own part, and the compass' disturbance varies along the way.
The fields:

| field | what it is | per |
|---|---|---|
| `wheel_scale_mean`, `wheel_scale_sd` | the chassis covers (1 + scale) of what a timed drive asks | robot |
| `wheel_slip_sd` | a drive's own part of that scale | drive |
| `drive_bias_mean_deg`, `drive_bias_sd_deg` | the direction the chassis drives, off where it faces | robot |
| `drive_noise_sd_deg` | a drive's own part of that direction (where the drift correction settles) | drive |
| `compass_bias_sd_deg` | an error of every compass reading, the same all trial | robot |
| `compass_noise_sd_deg` | local magnetic disturbance of the compass | along the way |
| `correlation_cm` | how far the compass' disturbance stays correlated (Ornstein–Uhlenbeck in cm driven) | |
| `ranger_noise_sd_cm` | sd of an ultrasonic reading | reading |
| `beacon_size_noise_per_m` | relative sd of the beacon's apparent area, per metre of range | look |
| `read_probability_centre` | a tag centred in the down camera is legible in an encounter | encounter |
| `read_probability_edge` | the same at the edge of the camera's whole-tag view | encounter |

Why these and no others: dead reckoning errs by the wheels (a timed drive, no encoders) and by the
heading held while driving, so its error grows with the distance driven; a beacon fix errs by the
compass reading it is taken along and by the range (the ultrasound up to 300 cm, the beacon's
apparent size beyond, whose edge pixels make the area's relative error grow with the range); a tag
is read or not depending on where it lies in the image (focus and glare fall off towards the edge,
so an aligned look reads better than the survey's passing one).

A profile's settings are **inputs**: `ideal` has no error; `iant-2015` was identified so that the
project's own calibration measures the paper's §3.4 figures (README: the virtual iAnt). What a
swarm of such robots collects is a result and is never tuned.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError

PROFILES_DIR = Path(__file__).with_name("profiles")
DEFAULT_PROFILE = "iant-2015"
_MAX_FILE_BYTES = 64 * 1024

# Bounds keep a profile physical: a compass off by more than a quarter turn is a broken robot, not
# an error-prone one. A drive's scale is floored at 0 (a wheel does not run backwards by error).
BOUNDS = {
    "wheel_scale_mean": (-0.5, 0.5),
    "wheel_scale_sd": (0.0, 1.0),
    "wheel_slip_sd": (0.0, 1.0),
    "drive_bias_mean_deg": (-45.0, 45.0),
    "drive_bias_sd_deg": (0.0, 90.0),
    "drive_noise_sd_deg": (0.0, 90.0),
    "compass_bias_sd_deg": (0.0, 45.0),
    "compass_noise_sd_deg": (0.0, 45.0),
    "correlation_cm": (1.0, 100_000.0),
    "ranger_noise_sd_cm": (0.0, 50.0),
    "beacon_size_noise_per_m": (0.0, 1.0),
    "read_probability_centre": (0.0, 1.0),
    "read_probability_edge": (0.0, 1.0),
}
_TEXT_FIELDS = ("name", "description")


@dataclass(frozen=True)
class RobotProfile:
    """A population of robots (see the module's table); the defaults are a robot with no error."""
    wheel_scale_mean: float = 0.0
    wheel_scale_sd: float = 0.0
    wheel_slip_sd: float = 0.0
    drive_bias_mean_deg: float = 0.0
    drive_bias_sd_deg: float = 0.0
    drive_noise_sd_deg: float = 0.0
    compass_bias_sd_deg: float = 0.0
    compass_noise_sd_deg: float = 0.0
    correlation_cm: float = 300.0
    ranger_noise_sd_cm: float = 0.0
    beacon_size_noise_per_m: float = 0.0
    read_probability_centre: float = 1.0
    read_probability_edge: float = 1.0
    name: str = "custom"
    description: str = ""

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name in _TEXT_FIELDS:
                if not isinstance(v, str) or len(v) > 2000:
                    raise UserError(f"robot profile: {f.name} must be a text of at most 2000 characters")
                continue
            lo, hi = BOUNDS[f.name]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
                raise UserError(f"robot profile: {f.name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
        if self.read_probability_edge > self.read_probability_centre:
            raise UserError("robot profile: read_probability_edge must not exceed read_probability_centre "
                            "(the edge of the view is never the better place to read)")

    @property
    def moves_exactly(self) -> bool:
        """No error of the wheels, the drive or the compass."""
        return not any((self.wheel_scale_mean, self.wheel_scale_sd, self.wheel_slip_sd, self.drive_bias_mean_deg,
                        self.drive_bias_sd_deg, self.drive_noise_sd_deg, self.compass_bias_sd_deg,
                        self.compass_noise_sd_deg))

    def scaled(self, motion: float = 1.0, sensing: float = 1.0) -> "RobotProfile":
        """Every error of motion and of the fix times `motion`; the read probabilities' shortfall
        from 1 times `sensing` (a profile with doubled error, for the known-answer tests)."""
        m = {k: getattr(self, k) * motion for k in BOUNDS
             if k.endswith(("_sd", "_sd_deg", "_sd_cm", "_mean", "_mean_deg", "_per_m"))}
        return replace(self, **m,
                       read_probability_centre=max(0.0, 1.0 - (1.0 - self.read_probability_centre) * sensing),
                       read_probability_edge=max(0.0, 1.0 - (1.0 - self.read_probability_edge) * sensing),
                       name=f"{self.name}×{motion:g}")

    def to_json(self) -> dict:
        return asdict(self)

    def draw(self, rng: np.random.Generator) -> "RobotConstants":
        """One robot of the population: its own constants, drawn once."""
        z = rng.normal(size=3)
        return RobotConstants(wheel_scale=self.wheel_scale_mean + self.wheel_scale_sd * float(z[0]),
                              drive_bias_deg=self.drive_bias_mean_deg + self.drive_bias_sd_deg * float(z[1]),
                              compass_bias_deg=self.compass_bias_sd_deg * float(z[2]))


@dataclass(frozen=True)
class RobotConstants:
    """What one robot drew from its profile (the ground truth of its build; trial.json lists it)."""
    wheel_scale: float
    drive_bias_deg: float
    compass_bias_deg: float

    def to_json(self) -> dict:
        return {k: round(v, 6) for k, v in asdict(self).items()}


IDEAL = RobotProfile(name="ideal", description="no error of any kind")


def parse_profile(data: object, where: str) -> RobotProfile:
    if not isinstance(data, dict):
        raise UserError(f"{where}: the top level must be a table")
    known = {f.name for f in fields(RobotProfile)}
    unknown = sorted(map(str, set(data) - known))
    if unknown:
        raise UserError(f"{where}: unknown field(s) {', '.join(k[:40] for k in unknown[:5])} "
                        f"(known: {', '.join(sorted(known))})")
    try:
        return RobotProfile(**data)
    except UserError as exc:
        raise UserError(f"{where}: {str(exc).removeprefix('robot profile: ')}") from None


def named_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILES_DIR.glob("*.toml"))


def load_profile(spec: str | Path) -> RobotProfile:
    """A named profile (`ideal`, `iant-2015`, …) or a profile file."""
    text_spec = str(spec)
    path = Path(spec)
    if not text_spec.endswith(".toml") and "/" not in text_spec:
        named = PROFILES_DIR / f"{text_spec}.toml"
        if not named.is_file():
            raise UserError(f"robot profile {text_spec[:60]!r}: not a named profile ({', '.join(named_profiles())}) "
                            "and not a .toml file")
        path = named
    try:
        raw = path.read_bytes()[: _MAX_FILE_BYTES + 1]
    except FileNotFoundError:
        raise UserError(f"{path}: no such robot profile") from None
    except OSError as exc:
        raise UserError(f"{path}: cannot read the robot profile ({exc.strerror or exc})") from None
    if len(raw) > _MAX_FILE_BYTES:
        raise UserError(f"{path}: a robot profile is a few lines, not over {_MAX_FILE_BYTES // 1024} KiB")
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise UserError(f"{path}: cannot read the robot profile ({str(exc).splitlines()[0]})") from None
    profile = parse_profile(data, str(path))
    return profile if "name" in data else replace(profile, name=path.stem)
