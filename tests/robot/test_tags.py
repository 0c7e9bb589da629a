"""Tag vision: real photos with floors, rendered floor frames across conditions, the id scheme."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from harvester_common.errors import UserError

from host.robot.render import Lighting, PlacedTag, floor_frame
from host.robot.tags import make_detector, parse_qr_payload, qr_payload, tag_image


def _photo_reads(folder: Path, detector_name: str) -> tuple[int, int]:
    detector = make_detector(detector_name)
    images = sorted(folder.glob("*.png"))
    read = 0
    for image in images:
        # Read the expected payload as bytes: some payloads hold \r\n, which text mode would fold.
        expected = image.with_suffix(".txt").read_bytes().decode("utf-8")
        found = [t.payload for t in detector.detect(cv2.imread(str(image)))]
        read += expected in found
    return read, len(images)


@pytest.mark.parametrize("folder, detector, floor, count", [
    ("qrcode-3", "zxing", 38, 42),  # the floor the issue sets; zxing reads 42 here
    ("qrcode-6", "zxing", 14, 15),  # reads 15
    ("qrcode-3", "opencv", 34, 42),  # OpenCV reads 36: the selectable fallback stays usable
])
def test_real_photos_are_read_to_their_exact_payload(qr_photos, folder, detector, floor, count):
    read, n = _photo_reads(qr_photos / folder, detector)
    assert n == count, f"expected {count} photos in {folder}, found {n}"
    assert read >= floor, f"{detector} read {read} of {n} photos in {folder}; floor is {floor}"


def _random_view(rng: np.random.Generator, family: str) -> tuple[PlacedTag, Lighting]:
    """A tag 60–200 px across at any rotation, slight perspective, with blur, noise and light."""
    lighting = Lighting(gain=rng.uniform(0.5, 1.2), gradient=rng.uniform(0.0, 0.4),
                        gradient_angle_deg=rng.uniform(0, 360), blur_sigma=rng.uniform(0.0, 1.5),
                        noise_sd=rng.uniform(0.0, 8.0))
    tag = PlacedTag(int(rng.integers(0, 256)), (rng.uniform(180, 460), rng.uniform(170, 310)),
                    rng.uniform(60, 200), rng.uniform(0, 360), family, tilt=rng.uniform(0.0, 0.2))
    return tag, lighting


@pytest.mark.parametrize("detector_name, family, floor", [
    ("zxing", "qr", 55),  # measured 97 of 100 on this generator
    ("opencv", "qr", 48),  # measured 87 of 100
    ("apriltag", "apriltag", 57),  # measured 100 of 100
])
def test_rendered_floor_frames_across_conditions(detector_name, family, floor):
    detector = make_detector(detector_name)
    rng = np.random.default_rng(7)
    n, read = 60, 0
    for _ in range(n):
        tag, lighting = _random_view(rng, family)
        frame = floor_frame([tag], rng, lighting=lighting)
        hits = [t for t in detector.detect(frame) if t.tag_id == tag.tag_id]
        if hits:
            read += 1
            x, y = hits[0].center
            # The reported position is the tag's centre, to a small fraction of its size.
            assert np.hypot(x - tag.center[0], y - tag.center[1]) < 0.1 * tag.side_px
    assert read >= floor, f"{detector_name} read {read} of {n} rendered floor frames; floor is {floor}"


@pytest.mark.parametrize("detector_name, family", [("zxing", "qr"), ("apriltag", "apriltag")])
def test_several_tags_in_one_frame_each_with_its_position(detector_name, family):
    rng = np.random.default_rng(3)
    placed = [PlacedTag(11, (140, 130), 110, 15, family), PlacedTag(200, (470, 150), 100, 200, family),
              PlacedTag(57, (320, 360), 120, 290, family)]
    frame = floor_frame(placed, rng, lighting=Lighting(noise_sd=3, blur_sigma=0.6))
    found = {t.tag_id: t for t in make_detector(detector_name).detect(frame)}
    assert set(found) == {11, 200, 57}
    for p in placed:
        x, y = found[p.tag_id].center
        assert np.hypot(x - p.center[0], y - p.center[1]) < 5.0
        assert abs(found[p.tag_id].side_px - p.side_px) < 0.1 * p.side_px


@pytest.mark.parametrize("detector_name", ["zxing", "opencv", "apriltag"])
def test_bare_floor_gives_no_tag(detector_name):
    detector = make_detector(detector_name)
    rng = np.random.default_rng(11)
    for _ in range(10):
        assert detector.detect(floor_frame([], rng, lighting=Lighting(noise_sd=6, gradient=0.3))) == []


def test_id_scheme_round_trips_and_ignores_foreign_payloads():
    assert [qr_payload(i) for i in (0, 7, 255, 1234)] == ["T000", "T007", "T255", "T1234"]
    for i in (0, 7, 255, 1234):
        assert parse_qr_payload(qr_payload(i)) == i
    for foreign in ("hello", "T12", "t001", "T001 ", "http://x/T001"):
        assert parse_qr_payload(foreign) is None
    with pytest.raises(ValueError):
        qr_payload(-1)


def test_printed_tag_image_decodes_to_its_own_id():
    detector = make_detector("zxing")
    for i in (0, 1, 99, 255):
        image = tag_image(i, "qr", module_px=6)
        assert [t.tag_id for t in detector.detect(image)] == [i]


def test_bad_detector_name_and_bad_image_are_clear_errors():
    with pytest.raises(UserError, match="unknown tag detector"):
        make_detector("barcode-o-matic")
    with pytest.raises(ValueError, match="not an image"):
        make_detector("zxing").detect(np.zeros((0, 0), np.uint8))


# One condition at a time, the others held at a typical view (a 110 px code, 30°, light blur,
# some noise and a gradient): the ranges where each detector was measured to read every frame,
# so a regression shows which condition it concerns. Outside them it starts to fail (zxing-cpp:
# codes under ~45 px, blur over ~2.5 px at 5 px per module).
_TYPICAL = dict(side=110.0, angle=30.0, blur=0.5, noise=3.0, gain=1.0, gradient=0.2, tilt=0.05)
_WORKING = {
    "zxing": {"side": (50, 250), "angle": (0, 330), "blur": (0, 2.4), "noise": (0, 40), "gain": (0.15, 1.6),
              "gradient": (0, 0.85), "tilt": (0, 0.5)},
    "apriltag": {"side": (30, 250), "angle": (0, 330), "blur": (0, 4.0), "noise": (0, 40), "gain": (0.25, 1.6),
                 "gradient": (0, 0.85), "tilt": (0, 0.5)},
}


@pytest.mark.parametrize("detector_name, axis", [(d, a) for d in _WORKING for a in _WORKING[d]])
def test_each_condition_across_its_working_range(detector_name, axis):
    family = "apriltag" if detector_name == "apriltag" else "qr"
    detector = make_detector(detector_name)
    rng = np.random.default_rng(1)
    lo, hi = _WORKING[detector_name][axis]
    read = 0
    for value in np.linspace(lo, hi, 12):
        c = dict(_TYPICAL, **{axis: float(value)})
        tag = PlacedTag(int(rng.integers(0, 256)), (320 + rng.uniform(-40, 40), 240 + rng.uniform(-40, 40)),
                        c["side"], c["angle"], family, c["tilt"])
        frame = floor_frame([tag], rng, lighting=Lighting(gain=c["gain"], gradient=c["gradient"],
                                                          gradient_angle_deg=45, blur_sigma=c["blur"],
                                                          noise_sd=c["noise"]))
        read += any(t.tag_id == tag.tag_id for t in detector.detect(frame))
    assert read >= 11, f"{detector_name} read {read} of 12 frames across {axis} {lo}..{hi}"
