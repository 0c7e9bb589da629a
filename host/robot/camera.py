"""Camera sources: a device, a video file, a folder of images, or frames rendered from a
simulated world. Each gives BGR frames through read() and raises CameraError when it cannot,
so the app can stop the motors and say what went wrong.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable
from urllib.parse import urlsplit, urlunsplit

import numpy as np

from harvester_common.errors import UserError

# OpenCV is imported where a source opens or reads: CameraError is importable without it.

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


class CameraError(UserError):
    """A camera that cannot be opened or stops giving frames."""


class DeviceCamera:
    """A camera by its OpenCV device index (e.g. 0 for /dev/video0)."""

    def __init__(self, index: int, width: int | None = 640, height: int | None = 480):
        import cv2  # heavy: imported when an image is handled

        self.name = f"camera {index}"
        self._cap = cv2.VideoCapture(index)
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"{self.name}: cannot open the device (is it plugged in and free?)")
        if width:
            self._cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            self._cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        # The robot looks after a motion: a queued frame would show where it was, not where it is.
        self._cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)

    def read(self) -> np.ndarray:
        self._cap.grab()  # drop the frame that may have waited in the driver during the motion
        ok, frame = self._cap.read()
        if not ok or frame is None:
            raise CameraError(f"{self.name}: the device stopped giving frames")
        return frame

    def close(self) -> None:
        self._cap.release()


STREAM_SCHEMES = ("rtsp://", "rtsps://", "http://", "https://")


class StreamCamera:
    """A network stream, as a phone's IP-camera app serves one (RTSP, or MJPEG over HTTP), opened
    with OpenCV's FFmpeg backend. A stream that drops is opened again once before giving up."""

    def __init__(self, url: str, open_timeout_ms: int = 5000, read_timeout_ms: int = 5000):
        import cv2  # heavy: imported when an image is handled

        self.url = url
        self.name = f"stream {_redacted(url)}"
        self._params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, open_timeout_ms, cv2.CAP_PROP_READ_TIMEOUT_MSEC, read_timeout_ms]
        self._cap = self._open()

    def _open(self):
        import cv2  # heavy: imported when an image is handled

        cap = cv2.VideoCapture(self.url, cv2.CAP_FFMPEG, self._params)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"{self.name}: cannot open the stream (is the camera app serving, and the URL right?)")
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        return cap

    def read(self) -> np.ndarray:
        for attempt in range(2):
            ok, frame = self._cap.read()
            if ok and frame is not None:
                return frame
            self._cap.release()
            if attempt == 0:
                try:
                    self._cap = self._open()
                except CameraError:
                    break
        raise CameraError(f"{self.name}: the stream stopped giving frames")

    def close(self) -> None:
        self._cap.release()


def _redacted(url: str) -> str:
    """The URL without a password, for messages."""
    parts = urlsplit(url)
    if parts.password:
        netloc = f"{parts.username}:***@{parts.hostname}" + (f":{parts.port}" if parts.port else "")
        return urlunsplit(parts._replace(netloc=netloc))
    return url


class VideoFileSource:
    """Frames of a video file, in order; loop=True starts again at the end."""

    def __init__(self, path: Path, loop: bool = False):
        import cv2  # heavy: imported when an image is handled

        self.path = Path(path)
        self.name = str(self.path)
        self.loop = loop
        if not self.path.is_file():
            raise CameraError(f"{self.path}: no such video file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            raise CameraError(f"{self.path}: not a video OpenCV can read")
        self._frames = 0

    def read(self) -> np.ndarray:
        import cv2  # heavy: imported when an image is handled

        ok, frame = self._cap.read()
        if (not ok or frame is None) and self.loop and self._frames:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, frame = self._cap.read()
        if not ok or frame is None:
            raise CameraError(f"{self.path}: no more frames after {self._frames}")
        self._frames += 1
        return frame

    def close(self) -> None:
        self._cap.release()


class ImageFolderSource:
    """The images of a folder in name order; loop=True starts again after the last."""

    def __init__(self, folder: Path, loop: bool = False):
        self.folder = Path(folder)
        self.name = str(self.folder)
        self.loop = loop
        if not self.folder.is_dir():
            raise CameraError(f"{self.folder}: no such folder")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"{self.folder}: no images ({', '.join(IMAGE_SUFFIXES)})")
        self._next = 0

    def read(self) -> np.ndarray:
        import cv2  # heavy: imported when an image is handled

        if self._next >= len(self.files):
            if not self.loop:
                raise CameraError(f"{self.folder}: no more images after {len(self.files)}")
            self._next = 0
        path = self.files[self._next]
        self._next += 1
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise CameraError(f"{path}: not an image OpenCV can read")
        return frame

    def close(self) -> None:
        pass


class BareFloorFrame(np.ndarray):
    """A simulated down camera's frame of bare floor: it knows that no tag, nor any of a tag's paper,
    lies in the frame's footprint (host.robot.virtual.DownView). Its decoder can read no code there and
    its candidate search finds no paper (the floor stays darker than the paper's threshold), so the
    robot's body skips both when `decode` is False. A real camera never gives one.

    `decode` True marks the bare frames the simulated camera samples (seeded) for the robot's decoder
    all the same, so a false read stays possible; the body hands what it read to `census`
    (a BareFloorCensus) to be counted."""

    decode: bool = False
    census: "BareFloorCensus | None" = None

    def reads(self, tags: list) -> None:
        """What the robot's decoder read on this frame (nothing, unless a false read)."""
        if self.census is not None:
            self.census.decoded(tags)


class BareFloorCensus:
    """A simulated down camera's frames by kind: all of them, the bare ones (no tag in the footprint),
    those of the bare ones the robot decoded anyway, and the codes it read on them (false reads)."""

    def __init__(self):
        self.frames = self.bare = self.bare_decoded = self.false_reads = 0

    def decoded(self, tags: list) -> None:
        self.bare_decoded += 1
        self.false_reads += len(tags)

    def to_json(self) -> dict:
        return {"frames": self.frames, "bare": self.bare, "bare_decoded": self.bare_decoded,
                "false_reads": self.false_reads}


class SyntheticSource:
    """Frames rendered on demand from a simulated world (the virtual robot's cameras)."""

    def __init__(self, render: Callable[[], np.ndarray], name: str = "synthetic"):
        self.name = name
        self._render = render

    def read(self) -> np.ndarray:
        return self._render()

    def close(self) -> None:
        pass


def open_source(spec: str, loop: bool = False):
    """'0' or 'device:0' → a device; rtsp://… or http(s)://… → a network stream; a folder → its
    images; a file → a video."""
    text = str(spec)
    if text.lower().startswith(STREAM_SCHEMES):
        return StreamCamera(text)
    if text.startswith("device:"):
        text = text[len("device:"):]
        if not text.isdigit():
            raise CameraError(f"camera {spec!r}: a device is device:N with N a number")
    if text.isdigit():
        return DeviceCamera(int(text))
    path = Path(text)
    if path.is_dir():
        return ImageFolderSource(path, loop)
    if path.is_file():
        return VideoFileSource(path, loop)
    raise CameraError(f"camera {spec!r}: not a device number, a folder of images, a video file or a stream URL (rtsp://, http://)")
