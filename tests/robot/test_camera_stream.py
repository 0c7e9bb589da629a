"""A camera that is a network stream (a phone's IP-camera app): MJPEG over HTTP from a server on
loopback, read through OpenCV's FFmpeg backend, and the tags in its frames decoded."""

from __future__ import annotations

import http.server
import threading

import cv2
import numpy as np
import pytest

from host.robot.camera import CameraError, StreamCamera, open_source
from host.robot.render import PlacedTag, floor_frame
from host.robot.tags import make_detector


class _MJPEG(http.server.BaseHTTPRequestHandler):
    frames: list[bytes] = []
    limit = 60  # frames, so the server always stops by itself

    def do_GET(self):
        if self.path != "/video":
            self.send_error(404)
            return
        self.send_response(200)
        self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        self.end_headers()
        try:
            for i in range(self.limit):
                jpg = self.frames[i % len(self.frames)]
                self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                 + str(len(jpg)).encode() + b"\r\n\r\n" + jpg + b"\r\n")
        except (BrokenPipeError, ConnectionResetError):
            pass

    def log_message(self, *args):
        pass


@pytest.fixture
def mjpeg_server():
    rng = np.random.default_rng(5)
    frames = []
    for k in range(3):
        img = floor_frame([PlacedTag(40 + k, (320.0, 240.0), 150.0, 10.0 * k)], rng)
        ok, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        frames.append(jpg.tobytes())
    _MJPEG.frames = frames
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _MJPEG)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def test_an_mjpeg_stream_is_a_camera_and_its_tags_are_read(mjpeg_server):
    camera = open_source(f"{mjpeg_server}/video")
    assert isinstance(camera, StreamCamera)
    try:
        detector = make_detector("zxing")
        payloads = set()
        for _ in range(6):
            frame = camera.read()
            assert frame.shape == (480, 640, 3)
            payloads |= {t.payload for t in detector.detect(frame)}
    finally:
        camera.close()
    assert payloads and payloads <= {"T040", "T041", "T042"}


def test_a_stream_that_is_not_there_is_a_clear_error(mjpeg_server):
    with pytest.raises(CameraError, match="cannot open the stream"):
        StreamCamera(f"{mjpeg_server}/nothing-here", open_timeout_ms=2000)


def test_a_password_in_the_url_stays_out_of_messages():
    from host.robot.camera import _redacted

    assert _redacted("rtsp://user:secret@10.0.0.5:8554/cam") == "rtsp://user:***@10.0.0.5:8554/cam"
