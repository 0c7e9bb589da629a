"""Robot profiles (host.field.profile) and the physical error they give a virtual robot
(host.field.physics): each robot draws its own constants, dead reckoning errs in proportion to the
distance driven, the compass reads off the chassis' facing, the down camera reads by where a tag
lies in its view, and bad profile files are one-line errors naming the field."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from harvester_common.errors import UserError
from host.field.physics import ErrorBody, ErrorDownView, ErrorFrontView, noisy_ranger
from host.field.profile import IDEAL, RobotProfile, load_profile, named_profiles, parse_profile
from host.robot.beacon import BeaconDetector, virtual_calibration
from host.robot.controller import RobotGeometry
from host.robot.protocol import encode_command
from host.robot.tags import make_detector, tag_candidates
from host.robot.virtual import World
from host.robot.virtual_firmware import Body, VirtualFirmware


def _drive(body, legs, cm=100.0):
    for heading in legs:
        body.heading = heading
        body.start_motion("DRIVE")
        for _ in range(int(cm / 0.815)):
            body.advance(0.815)  # 50 ms steps of the stand-in at 16.3 cm/s
    return body.x, body.y


def test_named_profiles_load_and_iant_2015_has_error():
    assert {"ideal", "iant-2015", "standin"} <= set(named_profiles())
    assert load_profile("ideal").moves_exactly
    assert not load_profile("iant-2015").moves_exactly
    assert load_profile("iant-2015").read_probability_centre < 1.0


def test_an_ideal_body_drives_exactly():
    legs = np.random.default_rng(1).uniform(0, 360, 20)
    exact = _drive(Body(), legs)
    body = ErrorBody(profile=IDEAL, rng=np.random.default_rng(3))
    assert _drive(body, legs) == pytest.approx(exact, abs=1e-9)
    assert body.facing == body.heading % 360.0


def test_the_standin_profile_is_the_former_body_exactly():
    legs = np.random.default_rng(2).uniform(0, 360, 20)
    old = _drive(Body(scale_error=0.03, heading_bias=2.0), legs)
    new = _drive(ErrorBody(profile=load_profile("standin"), rng=np.random.default_rng(5)), legs)
    assert new == pytest.approx(old, abs=1e-6)


def test_each_robot_draws_its_own_constants_with_the_profiles_spread():
    profile = RobotProfile(wheel_scale_sd=0.2, drive_bias_sd_deg=10.0, compass_bias_sd_deg=3.0)
    draws = [profile.draw(np.random.default_rng(i)) for i in range(600)]
    n = len(draws)
    tol = 3 / math.sqrt(2 * (n - 1))  # three relative standard errors of a sample sd
    for name, sd in (("wheel_scale", 0.2), ("drive_bias_deg", 10.0), ("compass_bias_deg", 3.0)):
        values = np.array([getattr(d, name) for d in draws])
        assert np.std(values, ddof=1) == pytest.approx(sd, rel=tol)
        assert abs(values.mean()) < 3 * sd / math.sqrt(n)


def test_dead_reckoning_error_grows_with_the_distance_driven():
    """Many robots each drive one straight leg: the miss's sd is proportional to the leg (the
    robot's own constants and the drive's own part both scale with it)."""
    profile = RobotProfile(wheel_scale_sd=0.1, wheel_slip_sd=0.05, drive_bias_sd_deg=4.0, drive_noise_sd_deg=3.0)
    for cm in (100.0, 300.0):
        ends = np.array([_drive(ErrorBody(profile=profile, rng=np.random.default_rng(i)), [0.0], cm)
                         for i in range(400)])
        n = len(ends)
        tol = 3 / math.sqrt(2 * (n - 1))
        along, across = np.std(ends[:, 1] - cm, ddof=1), np.std(ends[:, 0], ddof=1)
        driven = int(cm / 0.815) * 0.815
        assert along == pytest.approx(driven * math.hypot(0.1, 0.05), rel=tol + 0.02)
        assert across == pytest.approx(driven * math.radians(5.0), rel=tol + 0.02)


def test_two_drives_of_one_robot_err_independently_beyond_its_constants():
    """The drive's own part is drawn afresh for each drive: two legs of one robot differ by it."""
    profile = RobotProfile(wheel_slip_sd=0.1)
    diffs = []
    for i in range(300):
        body = ErrorBody(profile=profile, rng=np.random.default_rng(i))
        first = _drive(body, [0.0], 100.0)[1]
        body.x = body.y = 0.0
        second = _drive(body, [0.0], 100.0)[1]
        diffs.append(first - second)
    driven = int(100.0 / 0.815) * 0.815
    n = len(diffs)
    assert np.std(diffs, ddof=1) == pytest.approx(driven * 0.1 * math.sqrt(2), rel=3 / math.sqrt(2 * (n - 1)))


def test_the_compass_reads_off_the_chassis_and_the_cameras_see_along_the_chassis():
    profile = RobotProfile(compass_bias_sd_deg=10.0)
    body = ErrorBody(profile=profile, rng=np.random.default_rng(4))
    error = body.compass_error
    assert abs(error) > 0.5
    body.heading = 90.0
    assert body.facing == pytest.approx((90.0 - error) % 360.0)
    # the ranger is aimed where the chassis faces: a beacon straight along `facing` is in its cone
    world = World({})
    body.x, body.y = -200.0 * math.sin(math.radians(body.facing)), -200.0 * math.cos(math.radians(body.facing))
    assert world.ranger(body, 10.0) == pytest.approx(200.0 - 10.0 - 8.9, abs=0.5)


def test_a_ranger_reading_errs_by_its_sd_and_nothing_in_reach_still_reads_the_maximum():
    rng = np.random.default_rng(0)
    read = noisy_ranger(lambda body: 150.0, 2.0, rng)
    values = np.array([read(None) for _ in range(800)])
    assert np.std(values, ddof=1) == pytest.approx(2.0, rel=3 / math.sqrt(2 * 799))
    assert noisy_ranger(lambda body: 300.0, 2.0, rng)(None) == 300.0


def _view_with_tag_at(forward_cm: float, right_cm: float, seed: int, profile: RobotProfile):
    g = RobotGeometry()
    body = ErrorBody(profile=IDEAL, rng=np.random.default_rng(0))
    world = World({7: (right_cm, g.down_offset_cm + forward_cm, 0.0)})
    return ErrorDownView(world, body, g, np.random.default_rng(seed), profile, np.random.default_rng(10_000 + seed))


@pytest.mark.parametrize("forward, expected", [(0.0, 0.6), (3.2, 0.6 - 0.4 * 3.2 / 3.3)])
@pytest.mark.slow
def test_the_down_camera_reads_by_where_the_tag_lies(forward, expected):
    """At the centre a look reads with the centre's probability, at the edge of the whole-tag view
    with the edge's; one draw per encounter, so a second look agrees."""
    profile = RobotProfile(read_probability_centre=0.6, read_probability_edge=0.2)
    detector = make_detector("zxing")
    reads = []
    for i in range(80):
        view = _view_with_tag_at(forward, 0.0, i, profile)
        first = [t.tag_id for t in detector.detect(view.render())]
        assert first == [t.tag_id for t in detector.detect(view.render())]
        reads.append(first == [7])
        if not reads[-1]:
            assert tag_candidates(view.render()), "an illegible tag still shows its paper square"
    k, n = sum(reads), len(reads)
    assert abs(k / n - expected) < 3 * math.sqrt(expected * (1 - expected) / n)


def test_an_ideal_camera_reads_every_tag_wholly_in_view():
    detector = make_detector("zxing")
    for forward, right in ((0.0, 0.0), (2.5, -3.0), (-3.0, 4.0)):
        view = _view_with_tag_at(forward, right, 1, IDEAL)
        assert [t.tag_id for t in detector.detect(view.render())] == [7]


def test_the_beacons_size_noise_makes_the_far_fix_err_more():
    cal = virtual_calibration()
    detector = BeaconDetector(cal)
    g = RobotGeometry()
    spread = {}
    for d in (150.0, 450.0):
        errors = []
        for i in range(40):
            body = Body(x=0.0, y=-(d + g.robot_radius_cm))
            view = ErrorFrontView(World({}), body, g, np.random.default_rng(i), size_noise_per_m=0.05,
                                  noise_rng=np.random.default_rng(500 + i))
            sighting = detector.detect(view.render())
            errors.append(sighting.distance_cm - d)
        spread[d] = float(np.std(errors, ddof=1))
    assert spread[450.0] > 3 * spread[150.0]


def test_the_standin_drives_backwards_on_equal_negative_motor_commands():
    body = Body()
    fw = VirtualFirmware(body)
    fw.handle_line(encode_command(2, "MOTORS", -255, -255, 1000).rstrip(b"\n"))
    for _ in range(30):
        fw.step(50.0, wall_since_frame_ms=0.0)  # the host keeps the heartbeat
    assert body.y == pytest.approx(-16.3, abs=0.2) and abs(body.x) < 1e-9


@pytest.mark.parametrize("text, field", [
    ("wheel_slip = 0.1\n", "unknown field"),
    ("read_probability_centre = 1.5\n", "read_probability_centre must be a number in [0, 1]"),
    ("wheel_scale_sd = -0.1\n", "wheel_scale_sd must be a number"),
    ("compass_bias_sd_deg = 1e300\n", "compass_bias_sd_deg must be a number"),
    ("drive_noise_sd_deg = nan\n", "drive_noise_sd_deg must be"),
    ("ranger_noise_sd_cm = 'x'\n", "ranger_noise_sd_cm must be a number"),
    ("read_probability_centre = 0.3\nread_probability_edge = 0.5\n", "read_probability_edge must not exceed"),
    ("= 1\n", "cannot read"),
])
def test_a_bad_profile_file_is_a_one_line_error_naming_the_field(tmp_path, text, field):
    path = tmp_path / "robot.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=field.replace("[", r"\[").replace("]", r"\]")) as info:
        load_profile(path)
    assert "\n" not in str(info.value)


def test_an_unknown_name_is_refused_with_the_names_listed():
    with pytest.raises(UserError, match="ideal"):
        load_profile("iant-2099")


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(st.sampled_from(["wheel_scale_sd", "drive_bias_mean_deg", "read_probability_edge",
                                        "correlation_cm", "name", "x"]),
                       st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(), st.booleans(),
                                 st.text(max_size=5)), max_size=4))
def test_any_table_gives_a_profile_or_a_one_line_error(data):
    try:
        profile = parse_profile(data, "p.toml")
    except UserError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("p.toml: ")
    else:
        for k, v in data.items():
            assert getattr(profile, k) == v


def test_the_readme_shows_iant_2015_as_its_file_holds_it(repo_root):
    import re
    import tomllib

    text = (repo_root / "README.md").read_text()
    block = text.split("# host/field/profiles/iant-2015.toml", 1)[1].split("```", 1)[0]
    shown = tomllib.loads("\n".join(re.sub(r"\s+#.*$", "", line) for line in block.splitlines()[1:]))
    profile = load_profile("iant-2015")
    assert shown and all(getattr(profile, k) == v for k, v in shown.items()), shown
    from host.field.profile import PROFILES_DIR

    in_file = tomllib.loads((PROFILES_DIR / "iant-2015.toml").read_text())
    assert set(shown) == set(in_file) - {"name", "description", "wheel_scale_mean"}  # (a mean of 0, the default)
