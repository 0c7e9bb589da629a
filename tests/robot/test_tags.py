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


def _whole_frame_floor(tags, rng, width=640, height=480, lighting=Lighting(), texture=None):
    """floor_frame's own definition: each tag warped over the whole frame and blended everywhere
    (floor_frame warps and blends only the tag's box)."""
    import math

    from host.robot.render import _expose, _tag_quad, floor_texture
    from host.robot.tags import tag_matrix

    img = floor_texture(rng, width, height) if texture is None else texture.astype(np.float32, copy=True)
    for t in tags:
        modules = tag_matrix(t.tag_id, t.family).shape[0]
        module_px = max(2, int(math.ceil(t.side_px / modules)) * 2)
        printed = 25.0 + tag_image(t.tag_id, t.family, module_px=module_px, quiet_modules=2).astype(np.float32) * 200.0 / 255.0
        if not t.legible:
            modules_px = printed.shape[0] / (modules + 4)
            core = slice(int(2 * modules_px), int((2 + modules) * modules_px))
            printed[core, core] = cv2.GaussianBlur(printed[core, core], (0, 0), 2.0 * modules_px)
        s = printed.shape[0]
        dst = _tag_quad(t, 2 / modules)
        m = cv2.getPerspectiveTransform(np.array([[0, 0], [s, 0], [s, s], [0, s]], dtype=np.float32), dst)
        shrink = s / max(1.0, float(np.linalg.norm(dst[1] - dst[0])))
        if shrink > 1.5:
            printed = cv2.GaussianBlur(printed, (0, 0), 0.4 * shrink)
        warp = dict(flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        warped = cv2.warpPerspective(printed, m, (width, height), **warp)
        mask = cv2.warpPerspective(np.ones_like(printed), m, (width, height), **warp)
        img = img * (1.0 - mask) + warped
    return _expose(img, rng, lighting)


def test_a_floor_frame_is_the_whole_frame_warp_pixel_for_pixel():
    """Tags anywhere (cut by an edge, outside the frame), any size (shrunk or magnified), rotated,
    tilted, legible or smeared, one to four at a time, under random light."""
    rng = np.random.default_rng(2026)
    for _ in range(150):
        tags = [PlacedTag(int(rng.integers(0, 400)), (float(rng.uniform(-60, 700)), float(rng.uniform(-60, 540))),
                          float(rng.uniform(12, 220)), float(rng.uniform(0, 360)), tilt=float(rng.uniform(0, 0.3)),
                          legible=bool(rng.uniform() < 0.8)) for _ in range(int(rng.integers(1, 5)))]
        lighting = Lighting(gain=rng.uniform(0.6, 1.2), blur_sigma=rng.uniform(0.0, 1.0), noise_sd=rng.uniform(0.0, 4.0))
        seed = int(rng.integers(1 << 30))
        assert np.array_equal(floor_frame(tags, np.random.default_rng(seed), lighting=lighting),
                              _whole_frame_floor(tags, np.random.default_rng(seed), lighting=lighting)), tags


def test_a_floor_frame_exposed_by_the_tags_box_is_the_whole_frames_exposure():
    """Given the bare floor's frame, only the tags' box is exposed anew: pixel for pixel the frame
    exposed whole, for tags anywhere, at any size and blur, on frames of several sizes; a lighting
    that draws noise or has a gradient is exposed whole, and a frame with no tag in it is the bare one."""
    from host.robot.render import floor_texture

    rng = np.random.default_rng(2027)
    boxed = 0
    for width, height in ((640, 480), (320, 240), (203, 150)):
        for _ in range(60):
            lighting = Lighting(gain=float(rng.uniform(0.6, 1.2)), blur_sigma=float(rng.choice([0.0, 0.5, rng.uniform(0.1, 1.5)])),
                                noise_sd=float(rng.choice([0.0, 0.0, 2.0])), gradient=float(rng.choice([0.0, 0.0, 0.2])))
            texture = floor_texture(rng, width, height)
            bare = floor_frame([], rng, width, height, lighting, texture=texture)
            tags = [PlacedTag(int(rng.integers(0, 400)), (float(rng.uniform(-60, width + 60)), float(rng.uniform(-60, height + 60))),
                              float(rng.uniform(12, 180)), float(rng.uniform(0, 360)), legible=bool(rng.uniform() < 0.8))
                    for _ in range(int(rng.integers(0, 4)))]
            seed = int(rng.integers(1 << 30))
            whole = floor_frame(tags, np.random.default_rng(seed), width, height, lighting, texture=texture)
            by_box = floor_frame(tags, np.random.default_rng(seed), width, height, lighting, texture=texture, exposed=bare)
            assert np.array_equal(whole, by_box), (width, height, lighting, tags)
            boxed += lighting.noise_sd == 0 and not lighting.gradient and bool(tags)
    assert boxed >= 40  # most frames took the box's way
    texture = floor_texture(rng)
    bare = floor_frame([], rng, lighting=Lighting(blur_sigma=0.5), texture=texture)
    outside = floor_frame([PlacedTag(1, (-500.0, -500.0), 40.0)], rng, lighting=Lighting(blur_sigma=0.5),
                          texture=texture, exposed=bare)
    assert np.array_equal(outside, bare) and outside.flags.writeable


def test_a_printed_tag_is_kept_read_only_and_a_frame_drawn_again_from_it_is_the_same():
    """floor_frame keeps each tag as printed (an illegible one smeared): a second frame of the same
    scene, drawn from the kept print, has the first's pixels, and the kept print cannot be written."""
    from host.robot import render

    render._printed.cache_clear()
    tags = [PlacedTag(7, (200.0, 240.0), 120.0, 17.0), PlacedTag(9, (430.0, 230.0), 110.0, -31.0, legible=False)]
    texture = render.floor_texture(np.random.default_rng(3))
    first = floor_frame(tags, np.random.default_rng(4), lighting=Lighting(blur_sigma=0.5), texture=texture)
    assert render._printed.cache_info().misses == 2
    again = floor_frame(tags, np.random.default_rng(4), lighting=Lighting(blur_sigma=0.5), texture=texture)
    assert render._printed.cache_info().hits == 2
    assert np.array_equal(first, again)
    kept = render._printed(9, "qr", max(2, int(np.ceil(110.0 / render._modules(9, "qr"))) * 2), 2, False)
    with pytest.raises(ValueError):
        kept[0, 0] = 0.0
    smeared = kept[kept.shape[0] // 2 - 20:kept.shape[0] // 2 + 20, kept.shape[0] // 2 - 20:kept.shape[0] // 2 + 20]
    assert smeared.std() < 30.0  # its modules are grey, not ink and paper
