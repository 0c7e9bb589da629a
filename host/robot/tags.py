"""Floor tags: the id scheme, the tag images, and the detectors of the down camera.

Id scheme (what `harvester tags print` writes and the robot reports to the nest):
- QR tags (as in the paper): the payload is ``T`` followed by the id in at least three decimal
  digits (``T000`` … ``T255``), encoded as a version-1 QR code with error correction H, so a
  2 cm tag keeps its modules as large as possible and survives smudges.
- AprilTag 36h11 (option): the tag id is the marker id (0 … 586) of OpenCV's dictionary.

Detectors take a BGR or grayscale image and return every tag found with its payload, its id
(None for a foreign payload) and where it lies in the image. zxing-cpp is the default: on the
real photos in ../shared/testdata/qr-photos it reads all of qrcode-3 and qrcode-6, where
OpenCV's QR detector reads 36 of 42 and none of the small rotated codes.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from harvester_common.errors import UserError

from .components import bright_components

# OpenCV is imported in the functions that handle images: the id scheme and the command line's
# choices (DETECTORS, FAMILIES) are read without it.

QR_PREFIX = "T"
# ASCII digits only (\d would take any Unicode digit, so "T١٢٣" would read as 123), and a
# bounded count, so a printed payload of thousands of digits is foreign, not a huge int.
MAX_ID_DIGITS = 9
MAX_TAG_ID = 10**MAX_ID_DIGITS - 1
_QR_PAYLOAD = re.compile(rf"T([0-9]{{3,{MAX_ID_DIGITS}}})")
APRILTAG_IDS = 587  # markers in OpenCV's DICT_APRILTAG_36h11
FAMILIES = ("qr", "apriltag")
DETECTORS = ("zxing", "opencv", "apriltag")
DEFAULT_DETECTOR = "zxing"


@dataclass(frozen=True)
class Tag:
    """One tag seen in an image: corners are (4, 2) pixel coordinates, clockwise from top-left."""
    payload: str
    tag_id: int | None
    corners: np.ndarray
    family: str

    @property
    def center(self) -> tuple[float, float]:
        c = self.corners.mean(axis=0)
        return float(c[0]), float(c[1])

    @property
    def side_px(self) -> float:
        """Mean side length: how large the tag appears (for a distance or a sanity check)."""
        d = np.roll(self.corners, -1, axis=0) - self.corners
        return float(np.hypot(d[:, 0], d[:, 1]).mean())


def qr_payload(tag_id: int) -> str:
    if not 0 <= tag_id <= MAX_TAG_ID:
        raise ValueError(f"tag ids are 0..{MAX_TAG_ID}, got {tag_id}")
    return f"{QR_PREFIX}{tag_id:03d}"


def parse_qr_payload(payload: str) -> int | None:
    """The id of a harvester QR tag, or None when the payload follows another scheme.

    Payloads are untrusted (anyone can print a QR code): anything but ``T`` and 3 to 9 ASCII
    digits, of any length or content, not even a str, is foreign. So is any spelling of a
    number but its one canonical form, qr_payload(id) (T001, never T0001): one tag, one text,
    so that a plan, a claim and the nest's read-once rule cannot count one tag twice."""
    tag_id = qr_number(payload)
    return tag_id if tag_id is not None and payload == qr_payload(tag_id) else None


def qr_number(payload) -> int | None:
    """The number a ``T`` + 3…9 digits payload spells, canonical or not (T0001 → 1); None otherwise."""
    if not isinstance(payload, str) or len(payload) > 1 + MAX_ID_DIGITS:
        return None
    m = _QR_PAYLOAD.fullmatch(payload)
    return int(m.group(1)) if m else None


def tag_matrix(tag_id: int, family: str = "qr") -> np.ndarray:
    """The tag's modules as a uint8 image, one pixel per module, no quiet zone (0 black, 255 white)."""
    if family == "qr":
        import zxingcpp  # heavy: zxing-cpp, when a tag is drawn or read

        code = zxingcpp.create_barcode(qr_payload(tag_id), zxingcpp.BarcodeFormat.QRCode, ec_level="H")
        return np.ascontiguousarray(np.asarray(code.to_image(scale=1, add_quiet_zones=False)), dtype=np.uint8)
    if family == "apriltag":
        import cv2  # heavy: imported when an image is handled

        if not 0 <= tag_id < APRILTAG_IDS:
            raise ValueError(f"AprilTag 36h11 ids are 0..{APRILTAG_IDS - 1}, got {tag_id}")
        # 36h11 is 6×6 data bits in a black border: 8 modules across (the white margin is the
        # quiet zone, added by tag_image).
        return cv2.aruco.generateImageMarker(_apriltag_dictionary(), tag_id, 8, borderBits=1)
    raise ValueError(f"unknown tag family {family!r} (choose from {', '.join(FAMILIES)})")


def tag_image(tag_id: int, family: str = "qr", module_px: int = 8, quiet_modules: int = 2) -> np.ndarray:
    """The tag as printed: modules scaled to module_px pixels inside a white quiet zone."""
    import cv2  # heavy: imported when an image is handled

    m = tag_matrix(tag_id, family)
    big = cv2.resize(m, (m.shape[1] * module_px, m.shape[0] * module_px), interpolation=cv2.INTER_NEAREST)
    q = quiet_modules * module_px
    return cv2.copyMakeBorder(big, q, q, q, q, cv2.BORDER_CONSTANT, value=255)


def _apriltag_dictionary():
    import cv2  # heavy: imported when an image is handled

    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def _gray(image: np.ndarray) -> np.ndarray:
    import cv2  # heavy: imported when an image is handled

    if image is None or not isinstance(image, np.ndarray) or image.size == 0:
        raise ValueError("not an image")
    if image.ndim == 2:
        return image
    if image.ndim == 3 and image.shape[2] == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2GRAY)
    raise ValueError(f"an image must be grayscale or BGR, got shape {image.shape}")


class ZxingDetector:
    """QR tags with zxing-cpp (the default)."""
    name = "zxing"
    family = "qr"

    def __init__(self, try_downscale: bool = True):
        import zxingcpp  # heavy: zxing-cpp, when a tag is drawn or read

        self._zx = zxingcpp
        self._try_downscale = try_downscale

    def detect(self, image: np.ndarray) -> list[Tag]:
        found = self._zx.read_barcodes(_gray(image), formats=self._zx.BarcodeFormat.QRCode,
                                       try_downscale=self._try_downscale)
        tags = []
        for r in found:
            p = r.position
            corners = np.array([[p.top_left.x, p.top_left.y], [p.top_right.x, p.top_right.y],
                                [p.bottom_right.x, p.bottom_right.y], [p.bottom_left.x, p.bottom_left.y]],
                               dtype=np.float32)
            tags.append(Tag(r.text, parse_qr_payload(r.text), corners, "qr"))
        return tags


class OpenCVQRDetector:
    """QR tags with OpenCV's QRCodeDetector (selectable; reads fewer real photos)."""
    name = "opencv"
    family = "qr"

    def __init__(self):
        import cv2  # heavy: imported when an image is handled

        self._detector = cv2.QRCodeDetector()

    def detect(self, image: np.ndarray) -> list[Tag]:
        import cv2  # heavy: OpenCV (loaded by __init__ already)

        try:
            ok, texts, points, _ = self._detector.detectAndDecodeMulti(_gray(image))
        except cv2.error:  # OpenCV raises on some degenerate candidate quadrilaterals
            return []
        if not ok or points is None:
            return []
        return [Tag(t, parse_qr_payload(t), np.asarray(p, dtype=np.float32).reshape(4, 2), "qr")
                for t, p in zip(texts, points) if t]


class AprilTagDetector:
    """AprilTag 36h11 with OpenCV's aruco module (option)."""
    name = "apriltag"
    family = "apriltag"

    def __init__(self):
        import cv2  # heavy: imported when an image is handled

        params = cv2.aruco.DetectorParameters()
        # Subpixel corners make the reported centre steadier; the cost is small.
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        # With the default (0.125) a quad found inside a marker's data bits can shadow the
        # marker itself, which is then never decoded (seen on rotated rendered floors).
        params.minMarkerDistanceRate = 0.025
        self._detector = cv2.aruco.ArucoDetector(_apriltag_dictionary(), params)

    def detect(self, image: np.ndarray) -> list[Tag]:
        corners, ids, _ = self._detector.detectMarkers(_gray(image))
        if ids is None:
            return []
        return [Tag(str(int(i)), int(i), np.asarray(c, dtype=np.float32).reshape(4, 2), "apriltag")
                for c, i in zip(corners, ids.ravel())]


_DETECTORS = {"zxing": ZxingDetector, "opencv": OpenCVQRDetector, "apriltag": AprilTagDetector}


def make_detector(name: str = DEFAULT_DETECTOR):
    try:
        return _DETECTORS[name]()
    except KeyError:
        raise UserError(f"unknown tag detector {name!r} (choose from {', '.join(DETECTORS)})") from None


# ----------------------------------------------------------------------------- tags not yet read

CANDIDATE_THRESHOLD = 200  # paper white under the robot's light; a concrete floor stays below
CANDIDATE_MIN_AREA_PX = 300  # at 640 × 480: a sliver of a tag's paper at the edge of the view


@dataclass(frozen=True)
class Candidate:
    """A tag's printed square seen before (or without) reading its code: where to align to."""
    center: tuple[float, float]  # pixels, of the part in view
    area_px: int
    at_edge: bool  # cut by the frame: the tag's centre lies further out than `center`


def tag_candidates(image: np.ndarray, threshold: int = CANDIDATE_THRESHOLD,
                   min_area_px: int = CANDIDATE_MIN_AREA_PX) -> list[Candidate]:
    """The bright paper squares in a down-camera frame, largest first. The iAnt centres a tag in
    its down camera before it reads it (paper §3.4); this is what it centres on."""
    gray = _gray(image)
    h, w = gray.shape
    mask = (gray >= threshold).astype(np.uint8)
    stats, centroids = bright_components(mask)  # OpenCV's components, on the paper's box
    floor = min_area_px * (w * h) / (640 * 480)
    out = []
    for i in range(len(stats)):
        x, y, bw, bh, area = (int(v) for v in stats[i])
        if area >= floor:
            edge = x == 0 or y == 0 or x + bw >= w or y + bh >= h
            out.append(Candidate((float(centroids[i][0]), float(centroids[i][1])), area, edge))
    return sorted(out, key=lambda c: -c.area_px)
