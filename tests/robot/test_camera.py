"""Camera sources: folders, video files, synthetic frames, and clear errors when they fail."""

import cv2
import numpy as np
import pytest

from host.robot.camera import (CameraError, ImageFolderSource, SyntheticSource, VideoFileSource,
                               open_source)


def _frames(n):
    return [np.full((48, 64, 3), 30 * (i + 1), np.uint8) for i in range(n)]


def test_folder_gives_its_images_in_name_order_then_stops_or_loops(tmp_path):
    for i, f in enumerate(_frames(3)):
        cv2.imwrite(str(tmp_path / f"frame_{i:02d}.png"), f)
    (tmp_path / "notes.txt").write_text("not a frame")
    src = open_source(str(tmp_path))
    assert isinstance(src, ImageFolderSource)
    assert [int(src.read()[0, 0, 0]) for _ in range(3)] == [30, 60, 90]
    with pytest.raises(CameraError, match="no more images"):
        src.read()
    looping = ImageFolderSource(tmp_path, loop=True)
    assert [int(looping.read()[0, 0, 0]) for _ in range(4)] == [30, 60, 90, 30]


def test_video_file_frames_in_order(tmp_path):
    path = tmp_path / "run.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    assert writer.isOpened(), "OpenCV here cannot write MJPG video"
    for f in _frames(4):
        writer.write(f)
    writer.release()
    src = open_source(str(path))
    assert isinstance(src, VideoFileSource)
    levels = [int(src.read()[..., 0].mean()) for _ in range(4)]
    assert levels == sorted(levels) and abs(levels[0] - 30) < 6 and abs(levels[-1] - 120) < 6
    with pytest.raises(CameraError, match="no more frames after 4"):
        src.read()


def test_synthetic_source_renders_on_each_read():
    count = iter(range(100))
    src = SyntheticSource(lambda: np.full((4, 4, 3), next(count), np.uint8))
    assert [int(src.read()[0, 0, 0]) for _ in range(3)] == [0, 1, 2]


@pytest.mark.parametrize("spec, message", [
    ("device:99", "cannot open the device"),
    ("device:x", "device:N"),
    ("/nonexistent/dir", "not a device number, a folder"),
])
def test_a_missing_camera_is_a_clear_error(spec, message):
    with pytest.raises(CameraError, match=message):
        open_source(spec)


def test_empty_folder_and_bad_video_are_clear_errors(tmp_path):
    with pytest.raises(CameraError, match="no images"):
        open_source(str(tmp_path))
    bad = tmp_path / "x.avi"
    bad.write_bytes(b"garbage" * 10)
    with pytest.raises(CameraError):
        src = open_source(str(bad))
        src.read()
