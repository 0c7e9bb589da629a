"""The bright blobs labelled on their bounding box are OpenCV's components of the whole mask: the
same order, boxes, areas, and centroids to the bit, on one thread or two."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from host.robot.components import bright_components


def _opencv(mask):
    import cv2

    _, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    return stats[1:], centroids[1:]


def _same(mask) -> None:
    stats, centroids = bright_components(mask)
    want_stats, want_centroids = _opencv(mask)
    assert stats.dtype == want_stats.dtype and centroids.dtype == want_centroids.dtype
    assert np.array_equal(stats, want_stats), (stats, want_stats)
    assert np.array_equal(centroids, want_centroids), np.abs(centroids - want_centroids).max()


@st.composite
def masks(draw):
    """Speckle of any density, with blobs anywhere (odd and even offsets, at the edges)."""
    import cv2

    h, w = draw(st.integers(1, 240)), draw(st.integers(1, 330))
    seed = draw(st.integers(0, 2**32 - 1))
    g = np.random.default_rng(seed)
    density = draw(st.sampled_from([0.0, 0.0005, 0.01, 0.3, 0.6]))
    mask = np.where(g.uniform(size=(h, w)) < density, 255, 0).astype(np.uint8)
    for _ in range(draw(st.integers(0, 4))):
        cv2.ellipse(mask, (int(g.integers(-20, w + 20)), int(g.integers(-20, h + 20))),
                    (int(g.integers(1, 90)), int(g.integers(1, 90))), float(g.uniform(0, 180)), 0, 360,
                    int(g.choice([1, 255])), -1)
    return mask


@pytest.mark.parametrize("threads", [1, 2])
@settings(max_examples=300, deadline=None)
@given(mask=masks())
def test_any_mask_gives_opencvs_components_of_the_whole_mask(threads, mask):
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        _same(mask)
    finally:
        cv2.setNumThreads(before)


def test_an_empty_mask_has_no_components_and_a_full_one_has_one():
    stats, centroids = bright_components(np.zeros((480, 640), np.uint8))
    assert stats.shape == (0, 5) and centroids.shape == (0, 2)
    _same(np.full((480, 640), 255, np.uint8))
    _same(np.full((1, 1), 1, np.uint8))


def test_the_down_cameras_tag_candidates_are_opencvs_on_rendered_frames():
    """Tags of every size and angle, cut by any edge of the frame: the paper's blobs as OpenCV
    labels the whole frame."""
    from host.robot.render import PlacedTag, floor_frame, floor_texture
    from host.robot.tags import CANDIDATE_THRESHOLD, _gray
    from host.robot.virtual import DOWN_LIGHTING

    g = np.random.default_rng(8)
    texture = floor_texture(g)
    for _ in range(60):
        tags = [PlacedTag(int(g.integers(0, 200)), (float(g.uniform(-60, 700)), float(g.uniform(-60, 540))),
                          float(g.uniform(30, 160)), float(g.uniform(0, 360)))
                for _ in range(int(g.integers(0, 4)))]
        frame = floor_frame(tags, g, lighting=DOWN_LIGHTING, texture=texture)
        _same((_gray(frame) >= CANDIDATE_THRESHOLD).astype(np.uint8))


@pytest.mark.parametrize("bad", [np.zeros((4, 4), np.int32), np.zeros((4, 4, 3), np.uint8), np.zeros(7, np.uint8)])
def test_what_is_not_a_2d_uint8_mask_is_refused(bad):
    with pytest.raises(ValueError, match="2-D uint8"):
        bright_components(bad)
