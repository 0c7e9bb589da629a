"""The nest beacon seen by the front camera: the largest bright blob, its bearing from the
image centre, and a distance from its apparent size through a calibration fit.

The beacon is an illuminated cylinder (spec §6); thresholding at about 240 of 255 keeps it
and little else. A glossy floor mirrors it, and floor glints can be large, so everything
below the horizon row is masked: with a level camera mounted below the beacon's top, the
part of the beacon above the horizon is always in view and a floor reflection never is.
Distance follows d = a · area^b + c (the original iAnt fit was 1481·area^−0.5127 − 50 cm at
192 × 144), the area first corrected to what it would be on the camera's axis and rescaled to
the calibration's resolution, so one fit serves any bearing and any frame size.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from harvester_common.errors import UserError
from harvester_common.storage import write_json_atomic

from .components import bright_components
from .render import BeaconScene, FrontCamera, beacon_frame

DEFAULT_THRESHOLD = 240
DEFAULT_HFOV_DEG = 60.0
DEFAULT_MASK_BELOW = 0.5  # the horizon of a level camera: the image's middle row
MIN_AREA_PX = 12  # at 640 × 480; smaller blobs are noise or far lamps
CALIBRATION_FORMAT = 1


@dataclass(frozen=True)
class BeaconCalibration:
    """The distance model d = a·area^b + c (cm, area in pixels at width × height)."""
    a: float
    b: float
    c: float
    width: int
    height: int
    threshold: int = DEFAULT_THRESHOLD
    hfov_deg: float = DEFAULT_HFOV_DEG
    mask_below: float | None = DEFAULT_MASK_BELOW
    format: int = CALIBRATION_FORMAT

    def distance_cm(self, area_px: float, width: int, height: int) -> float:
        area = area_px * (self.width * self.height) / float(width * height)
        return self.a * area ** self.b + self.c

    def save(self, path: Path) -> None:
        write_json_atomic(path, asdict(self))

    @classmethod
    def load(cls, path: Path) -> "BeaconCalibration":
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise UserError(f"{path}: no such calibration file") from None
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise UserError(f"{path}: not a beacon calibration ({exc})") from None
        if not isinstance(data, dict) or data.get("format") != CALIBRATION_FORMAT:
            raise UserError(f"{path}: not a beacon calibration of format {CALIBRATION_FORMAT} "
                            "(write one with `harvester beacon calibrate`)")
        try:
            return cls(**data)
        except TypeError as exc:
            raise UserError(f"{path}: bad beacon calibration: {exc}") from None


@dataclass(frozen=True)
class BeaconSighting:
    area_px: int
    centroid: tuple[float, float]
    bbox: tuple[int, int, int, int]  # x, y, width, height
    bearing_deg: float  # positive: the beacon is to the right of the camera's axis
    distance_cm: float | None  # None without a calibration


class BeaconDetector:
    def __init__(self, calibration: BeaconCalibration | None = None, threshold: int | None = None,
                 hfov_deg: float | None = None, mask_below: float | None | str = "calibration",
                 min_area_px: int = MIN_AREA_PX):
        cal = calibration
        self.calibration = cal
        self.threshold = threshold if threshold is not None else (cal.threshold if cal else DEFAULT_THRESHOLD)
        self.hfov_deg = hfov_deg if hfov_deg is not None else (cal.hfov_deg if cal else DEFAULT_HFOV_DEG)
        if mask_below == "calibration":
            mask_below = cal.mask_below if cal else DEFAULT_MASK_BELOW
        if mask_below is not None and not 0.0 < mask_below <= 1.0:
            raise UserError(f"mask_below must be a fraction of the image height in (0, 1], got {mask_below}")
        if not 1 <= self.threshold <= 255:
            raise UserError(f"threshold must be 1..255, got {self.threshold}")
        if not 1.0 <= self.hfov_deg < 180.0:
            raise UserError(f"horizontal field of view must be 1..180°, got {self.hfov_deg}")
        self.mask_below = mask_below
        self.min_area_px = min_area_px

    def bright_mask(self, image: np.ndarray) -> np.ndarray:
        mask = self._bright(image)
        if self.mask_below is not None:
            mask[self._horizon(mask.shape[0]):] = 0
        return mask

    def _bright(self, image: np.ndarray) -> np.ndarray:
        import cv2  # heavy: imported when an image is handled

        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        _, mask = cv2.threshold(gray, self.threshold - 1, 255, cv2.THRESH_BINARY)
        return mask

    def _horizon(self, height: int) -> int:
        """The first row masked."""
        return int(round(self.mask_below * height))

    def detect(self, image: np.ndarray) -> BeaconSighting | None:
        if image is None or not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
            raise ValueError("not an image")
        import cv2  # heavy: imported when an image is handled

        h, w = image.shape[:2]
        # Only the rows above the horizon can hold the blob: the components of those rows alone, their
        # stats and centroids, are the bright mask's (whose rows below are all 0).
        mask = self._bright(image if self.mask_below is None else image[:self._horizon(h)])
        if mask.size == 0:
            return None
        # OpenCV's components, labelled on the box that holds the bright pixels (host.robot.components)
        stats, centroids = bright_components(mask)
        if len(stats) == 0:
            return None
        best = int(np.argmax(stats[:, cv2.CC_STAT_AREA]))
        area = int(stats[best, cv2.CC_STAT_AREA])
        # Scale the noise floor with resolution so a 192 × 144 camera is treated alike.
        if area < self.min_area_px * (w * h) / (640 * 480):
            return None
        cx, cy = (float(v) for v in centroids[best])
        focal = (w / 2.0) / math.tan(math.radians(self.hfov_deg) / 2.0)
        # Pixel i covers [i, i + 1): its centre is at i + 0.5 from the image's left edge.
        bearing = math.degrees(math.atan((cx + 0.5 - w / 2.0) / focal))
        x, y, bw, bh = (int(stats[best, k]) for k in (cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP,
                                                        cv2.CC_STAT_WIDTH, cv2.CC_STAT_HEIGHT))
        distance = (self.calibration.distance_cm(on_axis_area(area, bearing), w, h)
                    if self.calibration else None)
        return BeaconSighting(area, (cx, cy), (x, y, bw, bh), bearing, distance)


def on_axis_area(area_px: float, bearing_deg: float) -> float:
    """The area the blob would have if centred: through a pinhole an upright object at bearing
    θ looks 1/cos θ taller and 1/cos² θ wider than on the axis at the same distance."""
    return area_px * math.cos(math.radians(bearing_deg)) ** 3


def fit_calibration(areas_px, distances_cm, width: int, height: int, threshold: int = DEFAULT_THRESHOLD,
                    hfov_deg: float = DEFAULT_HFOV_DEG,
                    mask_below: float | None = DEFAULT_MASK_BELOW) -> BeaconCalibration:
    """Least-squares fit of d = a·area^b + c, started from the log–log line with c = 0."""
    from scipy.optimize import OptimizeWarning, curve_fit  # heavy: scipy, for the fit

    area = np.asarray(areas_px, dtype=float)
    dist = np.asarray(distances_cm, dtype=float)
    if area.shape != dist.shape or area.size < 3:
        raise UserError(f"a calibration needs at least 3 measured distances, got {area.size}")
    if np.any(area <= 0) or np.any(dist <= 0):
        raise UserError("every calibration image needs a visible beacon and a positive distance")
    if np.unique(dist).size < 3:
        raise UserError("a calibration needs at least 3 different distances")
    slope, intercept = np.polyfit(np.log(area), np.log(dist), 1)

    def model(x, a, b, c):
        return a * np.power(x, b) + c

    try:
        with warnings.catch_warnings():
            # An exact fit through 3 points has no covariance; the fit itself is fine.
            warnings.simplefilter("ignore", OptimizeWarning)
            (a, b, c), _ = curve_fit(model, area, dist, p0=(math.exp(intercept), slope, 0.0), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        raise UserError(f"the distance model did not fit these measurements ({exc})") from None
    if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)) or b >= 0:
        raise UserError("the distance model did not fit: the beacon should look smaller further away")
    return BeaconCalibration(float(a), float(b), float(c), int(width), int(height), int(threshold),
                             float(hfov_deg), mask_below)


def calibrate_from_images(images, distances_cm, detector: BeaconDetector) -> tuple[BeaconCalibration, list]:
    """Fits the model from frames taken at measured distances; returns it and the sightings."""
    sightings, areas = [], []
    sizes = set()
    for i, image in enumerate(images):
        s = detector.detect(image)
        if s is None:
            raise UserError(f"no beacon found in calibration image {i + 1} "
                            f"(threshold {detector.threshold}; is the beacon lit and above the horizon?)")
        sightings.append(s)
        areas.append(on_axis_area(s.area_px, s.bearing_deg))
        sizes.add(image.shape[:2])
    if len(sizes) > 1:
        raise UserError(f"calibration images differ in size: {sorted(sizes)}")
    h, w = sizes.pop()
    cal = fit_calibration(areas, distances_cm, w, h, detector.threshold, detector.hfov_deg, detector.mask_below)
    return cal, sightings


@lru_cache(maxsize=1)
def virtual_calibration() -> BeaconCalibration:
    """The fit for the rendered front camera (render.FrontCamera), as the virtual robot uses it.
    The same every time (fixed frames, a fixed seed): made once a process, not at every app's
    start (14 frames and a fit, a sixth of a second); a BeaconCalibration is frozen.

    A real camera differs: redo it with `harvester beacon calibrate`.
    """
    cam = FrontCamera()
    rng = np.random.default_rng(0)
    distances = np.arange(80.0, 620.0, 40.0)
    frames = [beacon_frame(BeaconScene(d, 0.0), rng, cam) for d in distances]
    detector = BeaconDetector(hfov_deg=cam.hfov_deg)
    cal, _ = calibrate_from_images(frames, distances, detector)
    return cal
