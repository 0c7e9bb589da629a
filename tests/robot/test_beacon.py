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


def _full_frame_cast(scene: BeaconScene, rng: np.random.Generator, camera: FrontCamera = FrontCamera()) -> np.ndarray:
    """The ray cast over every pixel of the frame: beacon_frame's own definition, before it cast only
    the beacon's band of columns."""
    import cv2

    w, h, f = camera.width, camera.height, camera.focal_px
    cy = h / 2.0
    rows = np.arange(h, dtype=np.float32)[:, None]
    room = np.where(rows < cy, 70.0 + 60.0 * (cy - rows) / cy, 55.0 + 20.0 * (rows - cy) / cy)
    img = np.broadcast_to(room, (h, w)).astype(np.float32).copy()
    u = (np.arange(w, dtype=np.float64) + 0.5 - w / 2.0) / f
    v = (np.arange(h, dtype=np.float64) + 0.5 - h / 2.0) / f
    b = math.radians(scene.bearing_deg)
    bx, bz = scene.distance_cm * math.sin(b), scene.distance_cm * math.cos(b)
    r = 8.9
    qa, qb, qc = u * u + 1.0, -2.0 * (u * bx + bz), bx * bx + bz * bz - r * r
    disc = qb * qb - 4.0 * qa * qc
    hit = (disc >= 0) & (bz > r)
    t = np.where(hit, (-qb - np.sqrt(np.where(hit, disc, 0.0))) / (2.0 * qa), np.inf)
    y_world = camera.height_cm - np.outer(v, t)
    beacon = (y_world >= 0.0) & (y_world <= 33.0) & hit[None, :]
    mirror = (y_world < 0.0) & (y_world >= -33.0) & hit[None, :]
    shade = np.ones(w)
    if hit.any():
        xs = u[hit] * t[hit] - bx
        shade[hit] = 0.97 + 0.03 * np.sqrt(np.clip(1.0 - (xs / r) ** 2, 0.0, 1.0))
    img[mirror] = (scene.beacon_level * scene.reflectivity * shade[None, :].repeat(h, 0))[mirror]
    img[beacon] = (scene.beacon_level * shade[None, :].repeat(h, 0))[beacon]
    for light in scene.lights:
        cv2.ellipse(img, (int(round(light.center[0])), int(round(light.center[1]))),
                    (int(round(light.axes[0])), int(round(light.axes[1]))), 0, 0, 360,
                    float(light.level), thickness=-1, lineType=cv2.LINE_AA)
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    if scene.noise_sd > 0:
        img = img + rng.normal(0.0, scene.noise_sd, img.shape).astype(np.float32)
    return cv2.cvtColor(np.clip(img, 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def test_the_cast_on_the_beacons_columns_is_the_full_frames_pixel_for_pixel():
    """Near, far, beside, behind (no beacon in the picture), with lamps, at two resolutions: the same
    pixels, and the same draws taken from the generator."""
    g = np.random.default_rng(11)
    for i in range(120):
        lights = () if i % 3 else (Light((float(g.uniform(0, 640)), float(g.uniform(0, 480))), (6.0, 3.0)),)
        scene = BeaconScene(float(g.uniform(5, 800)), float(g.uniform(-180, 180) if i % 2 else g.uniform(-35, 35)),
                            reflectivity=float(g.uniform(0.5, 1.0)), lights=lights, noise_sd=float(g.choice([0.0, 2.0])))
        camera = FrontCamera() if i % 4 else FrontCamera(192, 144, 50.0, 12.0)
        a, b = np.random.default_rng(i), np.random.default_rng(i)
        assert np.array_equal(beacon_frame(scene, a, camera), _full_frame_cast(scene, b, camera)), scene
        assert a.uniform() == b.uniform()


@pytest.mark.parametrize("mask_below", ["calibration", None, 0.3])
def test_the_sighting_from_the_rows_above_the_horizon_is_the_whole_masks(calibration, mask_below):
    """The detector looks only at the rows its mask keeps: the blob, its area, centroid and box are
    those of the whole frame's bright mask (the masked rows all 0)."""
    import cv2

    detector = BeaconDetector(calibration, mask_below=mask_below)
    rng = np.random.default_rng(13)
    seen = 0
    for _ in range(40):
        frame = beacon_frame(_cluttered_scene(rng, float(rng.uniform(30, 600)), float(rng.uniform(-40, 40))), rng)
        sighting = detector.detect(frame)
        mask = detector.bright_mask(frame)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
        if sighting is None:
            assert n <= 1 or stats[1:, cv2.CC_STAT_AREA].max() < detector.min_area_px
            continue
        seen += 1
        best = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        assert sighting.area_px == stats[best, cv2.CC_STAT_AREA]
        assert sighting.centroid == tuple(float(c) for c in centroids[best])
        assert sighting.bbox == tuple(int(stats[best, k]) for k in range(4))
    assert seen >= 30


def test_without_lamps_only_the_beacons_strip_is_blurred_afresh_and_the_pixels_are_the_whole_frames():
    """A frame without lamps is the blurred room with the beacon's strip blurred on its own: near, far,
    at the frame's edges and out of it, at two resolutions, pixel for pixel the whole frame's blur."""
    g = np.random.default_rng(12)
    edges = 0
    for i in range(300):
        camera = FrontCamera() if i % 3 else FrontCamera(192, 144, 50.0, 12.0)
        scene = BeaconScene(float(g.uniform(10, 700)), float(g.uniform(-45, 45) if i % 5 else g.uniform(-180, 180)),
                            reflectivity=float(g.uniform(0.5, 1.0)), noise_sd=float(g.choice([0.0, 2.0])))
        a, b = np.random.default_rng(i), np.random.default_rng(i)
        frame = beacon_frame(scene, a, camera)
        assert np.array_equal(frame, _full_frame_cast(scene, b, camera)), scene
        bright = np.flatnonzero((frame[:, :, 0] > 200).any(axis=0))
        edges += bool(bright.size) and (bright[0] < 8 or bright[-1] >= camera.width - 8)
    assert edges >= 5  # the strip met the frame's edge in some of them


@pytest.mark.parametrize("threads", [1, 2])
def test_the_detectors_labelling_gives_opencvs_default_labels_stats_and_centroids(threads):
    """The detector labels its mask with BBDT: on masks of blobs, speckle and random pixels, of many
    sizes, the same labels, stats and centroids as connectedComponentsWithStats (on 1 and 2 threads)."""
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        g = np.random.default_rng(21)
        for i in range(150):
            h, w = int(g.integers(1, 260)), int(g.integers(1, 700))
            mask = np.where(g.uniform(size=(h, w)) < g.choice([0.0, 0.01, 0.2, 0.5]), 255, 0).astype(np.uint8)
            for _ in range(int(g.integers(0, 4))):
                cv2.ellipse(mask, (int(g.integers(0, w)), int(g.integers(0, h))),
                            (int(g.integers(1, 80)), int(g.integers(1, 80))), float(g.uniform(0, 180)), 0, 360, 255, -1)
            a = cv2.connectedComponentsWithStats(mask, connectivity=8)
            b = cv2.connectedComponentsWithStatsWithAlgorithm(mask, 8, cv2.CV_32S, cv2.CCL_BBDT)
            assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:])), (i, h, w)
    finally:
        cv2.setNumThreads(before)
