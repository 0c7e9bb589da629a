"""Beacon vision on rendered scenes with distractors: bearing within 2°, distance within 10 %."""

import math

import numpy as np
import pytest

from host.robot.beacon import (BeaconCalibration, BeaconDetector, calibrate_from_images,
                               fit_calibration, virtual_calibration)
from host.robot.render import BeaconScene, FrontCamera, Light, beacon_frame
from harvester_common.errors import UserError


@pytest.fixture(scope="module")
def calibration() -> BeaconCalibration:
    """Fitted as a user would: frames at measured distances, beacon straight ahead."""
    rng = np.random.default_rng(1)
    distances = [100, 150, 200, 250, 300, 400, 500]
    frames = [beacon_frame(BeaconScene(d, 0.0), rng) for d in distances]
    cal, sightings = calibrate_from_images(frames, distances, BeaconDetector())
    assert all(abs(s.bearing_deg) < 0.5 for s in sightings)
    return cal


def _cluttered_scene(rng: np.random.Generator, distance: float, bearing: float) -> BeaconScene:
    """Lamps above the horizon smaller than the beacon, big glints on the floor below it."""
    lamps = [Light((rng.uniform(20, 620), rng.uniform(20, 200)), (rng.uniform(2, 5), rng.uniform(2, 5)))
             for _ in range(2)]
    glints = [Light((rng.uniform(40, 600), rng.uniform(280, 460)), (rng.uniform(15, 45), rng.uniform(5, 14)))]
    return BeaconScene(distance, bearing, reflectivity=rng.uniform(0.5, 1.0), lights=tuple(lamps + glints),
                       noise_sd=rng.uniform(1.0, 4.0))


def test_bearing_within_2_degrees_and_distance_within_10_percent_at_1_to_5_m(calibration):
    detector = BeaconDetector(calibration)
    rng = np.random.default_rng(5)
    worst_bearing = worst_distance = 0.0
    for distance in np.linspace(100, 500, 9):
        for _ in range(5):
            bearing = rng.uniform(-25, 25)
            s = detector.detect(beacon_frame(_cluttered_scene(rng, distance, bearing), rng))
            assert s is not None
            worst_bearing = max(worst_bearing, abs(s.bearing_deg - bearing))
            worst_distance = max(worst_distance, abs(s.distance_cm - distance) / distance)
    assert worst_bearing < 2.0
    assert worst_distance < 0.10


def test_floor_mask_is_what_keeps_a_big_glint_from_winning(calibration):
    rng = np.random.default_rng(2)
    scene = BeaconScene(400, 10.0, lights=(Light((160, 400), (60, 20)),))
    frame = beacon_frame(scene, rng)
    masked = BeaconDetector(calibration).detect(frame)
    assert abs(masked.bearing_deg - 10.0) < 2.0
    unmasked = BeaconDetector(calibration, mask_below=None).detect(frame)
    assert unmasked.centroid[1] > 300  # the glint, not the beacon


def test_calibration_is_resolution_independent(calibration):
    """A 192 × 144 camera (the original iAnt's) uses the 640 × 480 fit through area rescaling."""
    small = FrontCamera(width=192, height=144)
    detector = BeaconDetector(calibration)
    rng = np.random.default_rng(4)
    for d in (150, 300):
        s = detector.detect(beacon_frame(BeaconScene(d, 0.0, noise_sd=1.0), rng, small))
        assert abs(s.distance_cm - d) / d < 0.10


def test_fit_recovers_a_known_power_law():
    areas = np.array([600, 400, 250, 120, 60, 30.0])
    distances = 1481 * areas ** -0.5127 - 50  # the original iAnt fit
    cal = fit_calibration(areas, distances, 192, 144)
    assert cal.a == pytest.approx(1481, rel=1e-3)
    assert cal.b == pytest.approx(-0.5127, rel=1e-3)
    assert cal.c == pytest.approx(-50, abs=0.5)


def test_calibration_round_trips_through_its_file(tmp_path, calibration):
    path = tmp_path / "beacon.json"
    calibration.save(path)
    assert BeaconCalibration.load(path) == calibration
    path.write_text('{"format": 99}')
    with pytest.raises(UserError, match="format"):
        BeaconCalibration.load(path)
    with pytest.raises(UserError, match="no such"):
        BeaconCalibration.load(tmp_path / "missing.json")


def test_no_beacon_and_too_few_measurements():
    rng = np.random.default_rng(0)
    dark = beacon_frame(BeaconScene(300, 0.0, beacon_level=150.0), rng)  # beacon switched off
    assert BeaconDetector().detect(dark) is None
    with pytest.raises(UserError, match="at least 3"):
        fit_calibration([100, 50], [100, 200], 640, 480)
    with pytest.raises(UserError, match="no beacon found"):
        calibrate_from_images([dark] * 3, [100, 200, 300], BeaconDetector())
    with pytest.raises(UserError, match="smaller further away"):
        fit_calibration([100, 200, 400], [100, 200, 400], 640, 480)


def test_virtual_calibration_matches_the_virtual_camera():
    cal = virtual_calibration()
    detector = BeaconDetector(cal)
    rng = np.random.default_rng(9)
    for d in (120, 260, 480):
        s = detector.detect(beacon_frame(BeaconScene(d, -12.0), rng))
        assert abs(s.distance_cm - d) / d < 0.05
        assert math.isclose(s.bearing_deg, -12.0, abs_tol=1.0)
