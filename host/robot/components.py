"""The bright blobs of a binary mask: OpenCV's connected components, labelled on the mask's
bounding box only.

`cv2.connectedComponentsWithStats` costs about 1.7 ms on a 640 × 480 frame however little of it is
set (0.2 ms without the statistics; measured here), while a camera's bright mask (a tag's paper, the
lit beacon) holds a small patch or nothing. So the components are labelled on the rows and
columns that hold a set pixel, and their statistics moved back to the frame's coordinates: the same
components in the same order (a raster scan of the box meets the set pixels in the frame's order),
the same boxes and areas, and the same centroids to the bit — a centroid is the sum of its pixels'
coordinates, a whole number, over the area, so the box's sum plus area × offset is the frame's sum
(tests/robot/test_components.py compares every value with OpenCV's on the whole mask).
"""

from __future__ import annotations

import numpy as np


def bright_components(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(stats, centroids) of the 8-connected components of a uint8 mask's non-zero pixels: what
    `cv2.connectedComponentsWithStats(mask, connectivity=8)` gives for labels 1…n-1 (the
    background, label 0, left out): stats rows of x, y, width, height, area (int32), centroids
    rows of x, y (float64)."""
    import cv2  # heavy: imported when an image is handled

    if mask.ndim != 2 or mask.dtype != np.uint8:
        raise ValueError(f"a mask is a 2-D uint8 array, got {mask.dtype} of shape {mask.shape}")
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return np.zeros((0, 5), dtype=np.int32), np.zeros((0, 2), dtype=np.float64)
    cols = np.flatnonzero(mask.any(axis=0))
    # from even rows and columns: BBDT labels 2 × 2 blocks, numbered as the frame's grid of them meets them
    y0, x0 = int(rows[0]) & ~1, int(cols[0]) & ~1
    box = mask[y0:int(rows[-1]) + 1, x0:int(cols[-1]) + 1]
    # BBDT labels as OpenCV's default does, on one thread (tests/robot/test_beacon.py)
    _, _, stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(box, 8, cv2.CV_32S, cv2.CCL_BBDT)
    stats, centroids = stats[1:].copy(), centroids[1:]
    area = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    # each centroid's whole-number sum, recovered exactly (it is far below 2**53), then shifted
    sums = np.rint(centroids * area[:, None]) + area[:, None] * np.array([x0, y0], dtype=np.float64)
    stats[:, cv2.CC_STAT_LEFT] += x0
    stats[:, cv2.CC_STAT_TOP] += y0
    return stats, sums / area[:, None]
