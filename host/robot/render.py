"""Rendered camera frames: what the down camera sees of tags on a floor, and what the front
camera sees of the nest beacon. The tests, the benchmark and the virtual robot use them.

Both renderers are deterministic given a numpy Generator. Floors are a smooth random
texture with grain; the beacon is ray-cast as the exact cylinder of spec §6 through a pinhole
camera, with its mirror image in a glossy floor and optional bright distractors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from harvester_common.units import BEACON_RADIUS_CM

from .noise import PrefetchedNormals, normal_float32
from .tags import tag_image, tag_matrix

BEACON_HEIGHT_CM = 33.0
LENS_BLUR_SIGMA = 0.7  # px: the front camera's lens softness
# Columns a pixel's blur reaches on either side, and one more as a margin: OpenCV sizes a float
# image's Gaussian kernel as round(8·sigma + 1) | 1 taps (7 for this sigma: radius 3).
def _blur_reach(sigma: float) -> int:
    return (round(8 * sigma + 1) | 1) // 2 + 1 if sigma > 0 else 0


_BLUR_REACH = _blur_reach(LENS_BLUR_SIGMA)
# A strip blurred on its own starts and ends on a multiple of this many columns (or at the frame's
# edge), so OpenCV's vector loops meet its columns as they meet the whole frame's: a misaligned strip
# differs in the last bit of a float where its scalar tail falls.
_BLUR_ALIGN = 32


# ----------------------------------------------------------------------------- floor frames

@dataclass(frozen=True)
class PlacedTag:
    """A printed tag on the floor as the camera sees it: centre and code side in pixels."""
    tag_id: int
    center: tuple[float, float]
    side_px: float  # the code itself, without its white quiet zone
    angle_deg: float = 0.0
    family: str = "qr"
    tilt: float = 0.0  # perspective: the far edge is (1 − tilt) as long as the near edge
    legible: bool = True  # False: glare or defocus smears its modules (the paper square still shows)


@dataclass(frozen=True)
class Lighting:
    gain: float = 1.0  # overall exposure (paper white ≈ 225·gain)
    gradient: float = 0.0  # brightness falls by this fraction across the frame
    gradient_angle_deg: float = 0.0
    blur_sigma: float = 0.0  # Gaussian blur in pixels (defocus, motion)
    noise_sd: float = 0.0  # sensor noise, grey levels


def floor_texture(rng: np.random.Generator, width: int = 640, height: int = 480) -> np.ndarray:
    """Concrete-like grey floor: blotches of a few tens of pixels plus fine grain."""
    import cv2  # heavy: imported when an image is handled

    coarse = rng.normal(0.0, 1.0, (height // 32 + 2, width // 32 + 2)).astype(np.float32)
    blotch = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
    grain = rng.normal(0.0, 1.0, (height, width)).astype(np.float32)
    floor = 120.0 + 18.0 * blotch + 8.0 * grain
    return np.clip(floor, 40, 190).astype(np.float32)


def _tag_quad(t: PlacedTag, quiet_fraction: float) -> np.ndarray:
    """Corners (clockwise from top-left) of the printed tag with its quiet zone."""
    half = t.side_px * (1.0 + 2.0 * quiet_fraction) / 2.0
    far = half * (1.0 - t.tilt)
    local = np.array([[-far, -half], [far, -half], [half, half], [-half, half]], dtype=np.float64)
    a = math.radians(t.angle_deg)
    rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    return (local @ rot.T + np.asarray(t.center)).astype(np.float32)


def floor_frame(tags: list[PlacedTag], rng: np.random.Generator, width: int = 640, height: int = 480,
                lighting: Lighting = Lighting(), texture: np.ndarray | None = None,
                exposed: np.ndarray | None = None) -> np.ndarray:
    """A BGR frame of the floor seen from above with the given tags printed on white paper
    (texture: a floor_texture to reuse, as a robot moving over one floor does; exposed: that
    texture's frame with no tag, floor_frame([], …), kept by the caller).

    With `exposed` and a lighting that draws no noise and has no gradient, only the tags' boxes are
    exposed anew: the rest of the frame is the bare floor's pixels. The box is widened by the blur's
    reach and blurred from a strip aligned as beacon_frame's is, so each pixel is the whole frame's
    exposure (tests/robot/test_tags.py compares them)."""
    import cv2  # heavy: imported when an image is handled

    img = floor_texture(rng, width, height) if texture is None else texture.astype(np.float32, copy=True)
    by_box = exposed is not None and texture is not None and lighting.noise_sd <= 0 and not lighting.gradient
    changed = None  # (x0, x1, y0, y1): where the tags changed img
    quiet = 2
    for t in tags:
        modules = _modules(t.tag_id, t.family)
        module_px = max(2, int(math.ceil(t.side_px / modules)) * 2)  # render finer, then warp down
        printed = _printed(t.tag_id, t.family, module_px, quiet, t.legible)
        s = printed.shape[0]
        src = np.array([[0, 0], [s, 0], [s, s], [0, s]], dtype=np.float32)
        dst = _tag_quad(t, quiet / modules)
        m = cv2.getPerspectiveTransform(src, dst)
        # Shrinking by warpPerspective alone aliases; pre-blur to the target scale.
        shrink = s / max(1.0, float(np.linalg.norm(dst[1] - dst[0])))
        if shrink > 1.5:
            printed = cv2.GaussianBlur(printed, (0, 0), 0.4 * shrink)
        # Warped and blended over the tag's box only: outside it the warp gives 0 and its mask 0, so
        # the floor stays as it is (the margin holds the bilinear fringe of a source pixel, however
        # magnified); tests/robot/test_tags.py compares it with the warp of the whole frame.
        margin = 3 + int(math.ceil(2.0 / min(1.0, shrink)))
        x0, x1 = max(0, int(math.floor(dst[:, 0].min())) - margin), min(width, int(math.ceil(dst[:, 0].max())) + margin)
        y0, y1 = max(0, int(math.floor(dst[:, 1].min())) - margin), min(height, int(math.ceil(dst[:, 1].max())) + margin)
        if x1 <= x0 or y1 <= y0:
            continue  # wholly outside the frame
        box = np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]) @ m
        warped = cv2.warpPerspective(printed, box, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        mask = cv2.warpPerspective(np.ones_like(printed), box, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        img[y0:y1, x0:x1] = img[y0:y1, x0:x1] * (1.0 - mask) + warped
        changed = (x0, x1, y0, y1) if changed is None else (
            min(changed[0], x0), max(changed[1], x1), min(changed[2], y0), max(changed[3], y1))
    if not by_box:
        return _expose(img, rng, lighting)
    frame = exposed.copy()
    if changed is None:
        return frame
    reach = _blur_reach(lighting.blur_sigma)
    kx0, kx1 = max(0, changed[0] - reach), min(width, changed[1] + reach)  # the pixels the tags reach
    ky0, ky1 = max(0, changed[2] - reach), min(height, changed[3] + reach)
    lo = max(0, (kx0 - reach) // _BLUR_ALIGN * _BLUR_ALIGN)
    hi = min(width, -(-(kx1 + reach) // _BLUR_ALIGN) * _BLUR_ALIGN)
    top, bottom = max(0, ky0 - reach), min(height, ky1 + reach)
    strip = _expose(img[top:bottom, lo:hi], rng, lighting)
    frame[ky0:ky1, kx0:kx1] = strip[ky0 - top:ky1 - top, kx0 - lo:kx1 - lo]
    return frame


@lru_cache(maxsize=1024)
def _modules(tag_id: int, family: str) -> int:
    """Modules across the tag's code."""
    return tag_matrix(tag_id, family).shape[0]


@lru_cache(maxsize=256)
def _printed(tag_id: int, family: str, module_px: int, quiet: int, legible: bool) -> np.ndarray:
    """The tag as printed, in grey levels, before the camera: the same for every frame that shows it
    at this scale (kept, since an illegible tag's smear is a wide blur, about 2 ms)."""
    import cv2  # heavy: imported when an image is handled

    modules = _modules(tag_id, family)
    printed = tag_image(tag_id, family, module_px=module_px, quiet_modules=quiet).astype(np.float32)
    # Paper is not pure white and ink not pure black.
    printed = 25.0 + printed * (225.0 - 25.0) / 255.0
    if not legible:  # the modules smeared to grey: no decoder reads them, the paper stays bright
        modules_px = printed.shape[0] / (modules + 2 * quiet)
        core = slice(int(quiet * modules_px), int((quiet + modules) * modules_px))
        printed[core, core] = cv2.GaussianBlur(printed[core, core], (0, 0), 2.0 * modules_px)
    printed.flags.writeable = False  # shared between frames
    return printed


def _expose(img: np.ndarray, rng: np.random.Generator, lighting: Lighting) -> np.ndarray:
    import cv2  # heavy: imported when an image is handled

    h, w = img.shape
    if lighting.gradient:
        a = math.radians(lighting.gradient_angle_deg)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        ramp = ((xx - w / 2) * math.cos(a) + (yy - h / 2) * math.sin(a)) / math.hypot(w, h) + 0.5
        img = img * (1.0 - lighting.gradient * ramp)
    img = img * lighting.gain
    if lighting.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), lighting.blur_sigma)
    if lighting.noise_sd > 0:
        img = img + rng.normal(0.0, lighting.noise_sd, img.shape).astype(np.float32)
    gray = np.clip(img, 0, 255).astype(np.uint8)
    return cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)


# ----------------------------------------------------------------------------- beacon scenes

@dataclass(frozen=True)
class FrontCamera:
    """A level pinhole camera on the robot: its horizontal field of view and its height."""
    width: int = 640
    height: int = 480
    hfov_deg: float = 60.0
    height_cm: float = 10.0

    @property
    def focal_px(self) -> float:
        return (self.width / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)


@dataclass(frozen=True)
class Light:
    """A bright distractor (a lamp, a glint): an ellipse at a pixel position."""
    center: tuple[float, float]
    axes: tuple[float, float]
    level: float = 255.0


@dataclass(frozen=True)
class BeaconScene:
    distance_cm: float  # from the camera to the beacon's axis (the nest centre)
    bearing_deg: float  # positive: the beacon is to the right of the camera's axis
    reflectivity: float = 0.9  # of the floor: the mirror image's brightness relative to the beacon
    beacon_level: float = 252.0
    lights: tuple[Light, ...] = field(default_factory=tuple)
    noise_sd: float = 2.0


def beacon_frame(scene: BeaconScene, rng: "np.random.Generator | PrefetchedNormals", camera: FrontCamera = FrontCamera()) -> np.ndarray:
    """A BGR frame of the lit beacon in a dim room, ray-cast through the camera.

    The beacon covers a band of columns (those whose ray meets its cylinder): the ray cast is done on
    that band only, over the room's own picture, so a frame costs what the beacon covers; every pixel is
    what a cast over the whole frame gives (tests/robot/test_beacon.py compares them)."""
    import cv2  # heavy: imported when an image is handled

    w, h, f = camera.width, camera.height, camera.focal_px
    room = _room(w, h)

    # Ray-cast: camera frame x right, y down, z forward; pixels sampled at their centres.
    u = (np.arange(w, dtype=np.float64) + 0.5 - w / 2.0) / f
    b = math.radians(scene.bearing_deg)
    bx, bz = scene.distance_cm * math.sin(b), scene.distance_cm * math.cos(b)
    r = BEACON_RADIUS_CM
    # Intersection of the ray (t·u, t·1) with the circle of radius r around (bx, bz) in x–z.
    qa = u * u + 1.0
    qb = -2.0 * (u * bx + bz)
    qc = bx * bx + bz * bz - r * r
    disc = qb * qb - 4.0 * qa * qc
    hit = (disc >= 0) & (bz > r)  # a beacon beside or behind the camera is not in the picture
    columns = np.flatnonzero(hit)
    if scene.lights:  # lamps may lie anywhere: the whole frame is drawn, then blurred
        img = room.copy()
        if columns.size:
            _draw_beacon(img, scene, camera, hit, u, qa, qb, disc, bx, int(columns[0]), int(columns[-1]) + 1)
        for light in scene.lights:
            cv2.ellipse(img, (int(round(light.center[0])), int(round(light.center[1]))),
                        (int(round(light.axes[0])), int(round(light.axes[1]))), 0, 0, 360,
                        float(light.level), thickness=-1, lineType=cv2.LINE_AA)
        img = cv2.GaussianBlur(img, (0, 0), LENS_BLUR_SIGMA)
    else:
        # The blurred room is the same in every frame; only the columns the beacon's blur reaches
        # change. Those are blurred from a strip wide enough that the strip's own edges do not reach
        # them, so each pixel is the whole frame's blur (tests/robot/test_beacon.py compares them).
        img = _blurred_room(w, h).copy()
        if columns.size:
            first, end = int(columns[0]), int(columns[-1]) + 1
            lo = max(0, (first - 2 * _BLUR_REACH) // _BLUR_ALIGN * _BLUR_ALIGN)
            hi = min(w, -(-(end + 2 * _BLUR_REACH) // _BLUR_ALIGN) * _BLUR_ALIGN)
            strip = room[:, lo:hi].copy()
            _draw_beacon(strip, scene, camera, hit[lo:hi], u[lo:hi], qa[lo:hi], qb[lo:hi], disc[lo:hi], bx,
                         first - lo, end - lo)
            keep_lo, keep_hi = max(0, first - _BLUR_REACH), min(w, end + _BLUR_REACH)
            img[:, keep_lo:keep_hi] = cv2.GaussianBlur(strip, (0, 0), LENS_BLUR_SIGMA)[:, keep_lo - lo:keep_hi - lo]
    if scene.noise_sd > 0:
        img += normal_float32(rng, 0.0, scene.noise_sd, img.shape)
    return cv2.cvtColor(np.clip(img, 0, 255, out=img).astype(np.uint8), cv2.COLOR_GRAY2BGR)


def _draw_beacon(img: np.ndarray, scene: BeaconScene, camera: FrontCamera, hit, u, qa, qb, disc, bx: float,
                 first: int, end: int) -> None:
    """Writes the beacon and its mirror image into img's columns first:end (those whose ray meets it;
    hit, u, qa, qb, disc are per column of img)."""
    h, f = camera.height, camera.focal_px
    band = slice(first, end)
    hit_b, u_b, qa_b, qb_b, disc_b = hit[band], u[band], qa[band], qb[band], disc[band]
    t = np.where(hit_b, (-qb_b - np.sqrt(np.where(hit_b, disc_b, 0.0))) / (2.0 * qa_b), np.inf)  # per column
    # Height of the hit point above the floor for each row: camera height − t·v.
    v = (np.arange(h, dtype=np.float64) + 0.5 - h / 2.0) / f
    y_world = camera.height_cm - np.outer(v, t)
    beacon = (y_world >= 0.0) & (y_world <= BEACON_HEIGHT_CM) & hit_b[None, :]
    mirror = (y_world < 0.0) & (y_world >= -BEACON_HEIGHT_CM) & hit_b[None, :]
    # Lambert-ish shading across the cylinder keeps its rim a little darker, as a diffuser does.
    r = BEACON_RADIUS_CM
    shade = np.ones(t.size)
    xs = u_b[hit_b] * t[hit_b] - bx
    shade[hit_b] = 0.97 + 0.03 * np.sqrt(np.clip(1.0 - (xs / r) ** 2, 0.0, 1.0))
    part = img[:, band]  # a view: written in place
    part[mirror] = (scene.beacon_level * scene.reflectivity * shade[None, :].repeat(h, 0))[mirror]
    part[beacon] = (scene.beacon_level * shade[None, :].repeat(h, 0))[beacon]


@lru_cache(maxsize=8)
def _blurred_room(w: int, h: int) -> np.ndarray:
    """The room without the beacon, through the lens."""
    import cv2  # heavy: imported when an image is handled

    img = cv2.GaussianBlur(_room(w, h), (0, 0), LENS_BLUR_SIGMA)
    img.flags.writeable = False  # shared: each frame copies it
    return img


@lru_cache(maxsize=8)
def _room(w: int, h: int) -> np.ndarray:
    """The room without the beacon: a wall brightening upwards above the horizon, a darker floor below."""
    cy = h / 2.0
    rows = np.arange(h, dtype=np.float32)[:, None]
    room = np.where(rows < cy, 70.0 + 60.0 * (cy - rows) / cy, 55.0 + 20.0 * (rows - cy) / cy)
    img = np.broadcast_to(room, (h, w)).astype(np.float32)
    img.flags.writeable = False  # shared: each frame copies it
    return img
