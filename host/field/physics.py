"""One virtual robot's physical error, as its profile (host.field.profile) and its own draws make it:
the body that drives and turns, what its compass, ranger and front camera report, what its down
camera can read. The robot app sees only what these report.

A drive's own errors are drawn when it begins, so a leg errs in proportion to its length and two
legs err independently; the compass' local disturbance is an Ornstein–Uhlenbeck process in the
distance driven (correlated over `correlation_cm`: it changes over metres of floor, not from one
50 ms step to the next).
"""

from __future__ import annotations

import math

import numpy as np

from host.robot.virtual import DownView, FrontView
from host.robot.virtual_firmware import RANGE_MAX_CM, Body

from .profile import IDEAL, RobotConstants, RobotProfile


class _OU:
    """A zero-mean Ornstein–Uhlenbeck process of stationary sd `sd`, stepped in cm driven."""

    def __init__(self, sd: float, correlation_cm: float, rng: np.random.Generator):
        self.sd, self.length, self.rng = sd, correlation_cm, rng
        self.value = float(rng.normal(0.0, sd)) if sd > 0 else 0.0  # from the stationary distribution

    def step(self, cm: float) -> float:
        if self.sd > 0 and cm > 0:
            keep = math.exp(-cm / self.length)
            self.value = keep * self.value + math.sqrt(1.0 - keep * keep) * self.sd * float(self.rng.normal())
        return self.value


class ErrorBody(Body):
    """A body whose compass reads `heading` while the chassis faces `facing`, and which drives
    along neither exactly: the wheels cover (1 + scale) of the distance asked, in the direction
    facing + drive bias, each the robot's own constant plus a part drawn afresh for every drive
    (the timed drive's speed and the drift correction's set-point differ from one drive to the
    next: battery, floor, where the correction settles)."""

    def __init__(self, *args, profile: RobotProfile = IDEAL, constants: RobotConstants | None = None,
                 rng: np.random.Generator | None = None, **kw):
        super().__init__(*args, **kw)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.profile = profile
        self.constants = constants if constants is not None else profile.draw(self.rng)
        self.compass_noise = _OU(profile.compass_noise_sd_deg, profile.correlation_cm, self.rng)
        self.drive_scale = self.drive_heading = 0.0  # this drive's own parts
        self.start_motion("DRIVE")

    def start_motion(self, command: str) -> None:
        if command in ("DRIVE", "MOTORS"):
            p = self.profile
            self.drive_scale = p.wheel_slip_sd * float(self.rng.normal()) if p.wheel_slip_sd > 0 else 0.0
            self.drive_heading = p.drive_noise_sd_deg * float(self.rng.normal()) if p.drive_noise_sd_deg > 0 else 0.0

    @property
    def compass_error(self) -> float:
        """Degrees the compass reads over where the chassis faces."""
        return self.constants.compass_bias_deg + self.compass_noise.value

    @property
    def facing(self) -> float:
        return (self.heading - self.compass_error) % 360.0

    def advance(self, cm: float) -> None:
        c = self.constants
        self.compass_noise.step(abs(cm))  # backwards too: the disturbance varies with the ground covered
        h = math.radians(self.facing + c.drive_bias_deg + self.drive_heading)
        actual = cm * max(0.0, 1.0 + c.wheel_scale + self.drive_scale)
        self.x += actual * math.sin(h)
        self.y += actual * math.cos(h)
        self.farthest = max(self.farthest, math.hypot(self.x, self.y))
        self.trail.append((self.x, self.y))


def noisy_ranger(true_range, sd_cm: float, rng: np.random.Generator):
    """range_fn(body) with a reading's noise: an echo within the ranger's reach errs by N(0, sd);
    nothing in reach still reads the maximum."""
    if sd_cm <= 0:
        return true_range

    def read(body) -> float:
        r = true_range(body)
        return r if r >= RANGE_MAX_CM else max(2.0, r + sd_cm * float(rng.normal()))

    return read


class ErrorDownView(DownView):
    """The down camera with read errors. When a tag comes into view (an encounter) one draw u ~ U(0, 1)
    decides it for as long as it stays in view: a look reads it when u < p, where p falls linearly
    from `read_probability_centre` at the patch's centre to `read_probability_edge` at the edge of
    the whole-tag view (the larger of the two axes' fractions). So a look at a centred tag reads at
    least whatever a look off-centre reads in the same encounter, and an aligned robot reads best."""

    def __init__(self, world, body, geometry, rng: np.random.Generator, profile: RobotProfile,
                 noise_rng: np.random.Generator, **view):
        super().__init__(world, body, geometry, rng, **view)  # view: DownView's sample_rng, decode_every_frame
        self.p_centre, self.p_edge = profile.read_probability_centre, profile.read_probability_edge
        self.noise_rng = noise_rng
        self._draws: dict[int, float] = {}  # the tags in view at the last frame: their encounter's u
        self._best: dict[int, float] = {}  # and the best read probability of their encounter so far

    def render(self) -> np.ndarray:
        visible = list(self.visible())
        now = {tag_id for tag_id, *_ in visible}
        self._draws = {t: self._draws[t] if t in self._draws else float(self.noise_rng.uniform()) for t in sorted(now)}
        best = {t: self._best.get(t, 0.0) for t in now}
        for tag_id, _, right, forward, whole in visible:
            if whole:
                best[tag_id] = max(best[tag_id], self.read_probability(right, forward))
        self._best = best
        return super().render(visible)  # this frame's tags, found once

    def encounter_best(self, tag_id: int) -> float:
        """The best read probability any look of the tag's present encounter had (the ground truth of
        a detection trial: the tag was read if its draw fell below it); 0 when it is not in view."""
        return self._best.get(tag_id, 0.0)

    def read_probability(self, right: float, forward: float) -> float:
        edge = max(abs(right) / (self.half_w - 1.5), abs(forward) / (self.half_h - 1.5))
        return self.p_centre - (self.p_centre - self.p_edge) * min(1.0, edge)

    def legible(self, tag_id: int, right: float, forward: float, whole: bool) -> bool:
        # a tag cut by the frame is never read (its code, or the quiet zone round it, is cut)
        return whole and self._draws.get(tag_id, 1.0) < self.read_probability(right, forward)


class ErrorFrontView(FrontView):
    """The front camera with the beacon's apparent size noisy: its area errs by a relative sd of
    `beacon_size_noise_per_m` per metre of range (threshold flicker on the blob's edge, whose share
    of the blob grows with the range), so a distance from the size errs more the farther it is."""

    def __init__(self, *args, size_noise_per_m: float, noise_rng: np.random.Generator, **kw):
        super().__init__(*args, **kw)
        self.k, self.noise_rng = size_noise_per_m, noise_rng

    def apparent_distance(self, distance_cm: float) -> float:
        if self.k <= 0:
            return distance_cm
        # the area's error is relative (log-normal: it never turns the blob negative or huge)
        e = self.k * distance_cm / 100.0 * float(self.noise_rng.normal())
        return distance_cm * math.exp(-e / 2.0)  # area ∝ distance⁻²
