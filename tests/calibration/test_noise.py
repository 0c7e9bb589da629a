"""The virtual robot's noise: the defaults are the body the field always had; the random parts
and the camera's detection probability do what the noise file says."""

from __future__ import annotations

import math

import numpy as np
import pytest

from host.field.noise import DEFAULT_NOISE, NoisyBody, NoisyDownView, RobotNoise, load_noise
from host.robot.body import RobotGeometry
from host.robot.tags import make_detector
from host.robot.virtual import DownView, World
from host.robot.virtual_firmware import Body
from harvester_common.errors import UserError


def _drive(body, legs, rng):
    for heading in legs:
        body.heading = heading
        for _ in range(100):
            body.advance(0.815)  # 50 ms steps of the stand-in at 16.3 cm/s
    return body.x, body.y


def test_the_default_noise_is_the_bodys_old_bias_exactly():
    rng = np.random.default_rng(1)
    legs = rng.uniform(0, 360, 20)
    old = _drive(Body(scale_error=0.03, heading_bias=2.0), legs, rng)
    new = _drive(NoisyBody(noise=DEFAULT_NOISE, rng=np.random.default_rng(5)), legs, rng)
    assert new == old


def test_random_slip_and_compass_noise_spread_the_end_points_as_their_sd_says():
    """One straight metre, many robots: the spread along the track is the slip's sd, across it the
    compass noise's (correlated over far more than the metre, so nearly constant along it)."""
    noise = RobotNoise(wheel_scale_error=0.0, compass_bias_deg=0.0, wheel_slip_sd=0.05, compass_noise_sd_deg=3.0,
                       correlation_cm=10_000.0)
    ends = []
    for i in range(400):
        body = NoisyBody(noise=noise, rng=np.random.default_rng(i))
        ends.append(_drive(body, [0.0], None))
    x, y = np.array(ends).T
    n = len(x)
    along_sd, across_sd = np.std(y - 81.5, ddof=1), np.std(x, ddof=1)
    tol = 3 / math.sqrt(2 * (n - 1))  # the relative standard error of a sample sd, three times
    assert along_sd == pytest.approx(81.5 * 0.05, rel=tol)
    assert across_sd == pytest.approx(81.5 * math.radians(3.0), rel=tol)


def _world_with_one_tag_ahead():
    return World({7: (0.0, 12.0, 0.0)})  # under the down camera of a robot at (0, 0) facing north


@pytest.mark.parametrize("p", [0.0, 0.5])
def test_the_cameras_detection_probability_is_per_encounter(p):
    detector = make_detector("zxing")
    reads = []
    for i in range(60):
        body = Body()
        view = NoisyDownView(_world_with_one_tag_ahead(), body, RobotGeometry(), np.random.default_rng(i), p,
                             np.random.default_rng(1000 + i))
        first = [t.tag_id for t in detector.detect(view.render())]
        again = [t.tag_id for t in detector.detect(view.render())]
        assert first == again  # the same encounter: readable or not throughout
        reads.append(first == [7])
    k, n = sum(reads), len(reads)
    if p == 0:
        assert k == 0
    else:
        sd = math.sqrt(p * (1 - p) / n)
        assert abs(k / n - p) < 3 * sd


def test_a_perfect_camera_renders_what_the_plain_view_renders():
    world = _world_with_one_tag_ahead()
    a = DownView(world, Body(), RobotGeometry(), np.random.default_rng(3)).render()
    b = NoisyDownView(world, Body(), RobotGeometry(), np.random.default_rng(3), 1.0, np.random.default_rng(9)).render()
    assert np.array_equal(a, b)


def test_scaled_doubles_the_motion_and_halves_detection():
    n = RobotNoise(wheel_slip_sd=0.02, compass_noise_sd_deg=1.0).scaled(motion=2.0, detection=0.5)
    assert (n.wheel_scale_error, n.wheel_slip_sd, n.compass_bias_deg, n.compass_noise_sd_deg) == (0.06, 0.04, 4.0, 2.0)
    assert n.detection_probability == 0.5


@pytest.mark.parametrize("text, message", [
    ("wheel_slip = 0.1\n", "unknown field"),
    ("detection_probability = 1.5\n", "detection_probability must be a number in [0, 1]"),
    ("compass_bias_deg = 'x'\n", "compass_bias_deg must be a number"),
    ("wheel_slip_sd = nan\n", "wheel_slip_sd must be"),
    ("= 1\n", "cannot read"),
])
def test_a_bad_noise_file_is_a_one_line_error(tmp_path, text, message):
    path = tmp_path / "noise.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=message.replace("[", r"\[").replace("]", r"\]")) as info:
        load_noise(path)
    assert "\n" not in str(info.value)
