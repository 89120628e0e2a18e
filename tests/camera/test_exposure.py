"""Exposure times of frames: the MJPEG reader keeps X-Timestamp (with and without
Content-Length), a stream that is no multipart falls back to FFmpeg, a webcam drains
what the driver queued and takes its buffer timestamp."""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np
import pytest

from services.camera.frame import Frame
from services.camera.mjpeg import MjpegReader, NotMultipart
from services.camera.sources import StreamSource, WebcamSource
from services.camera.worker import _exposure


def _jpeg(value: int) -> bytes:
    return cv2.imencode(".jpg", np.full((24, 32, 3), value, np.uint8))[1].tobytes()


@pytest.fixture
def server():
    """Serves /lengths (parts with Content-Length), /bare (without) and /plain (a JPEG)."""
    now = time.time()

    class H(BaseHTTPRequestHandler):
        def log_message(self, *a):
            pass

        def do_GET(self):
            if self.path == "/plain":
                body = _jpeg(9)
                self.send_response(200)
                self.send_header("Content-Type", "image/jpeg")
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body)
                return
            self.send_response(200)
            self.send_header("Content-Type", 'multipart/x-mixed-replace; boundary="frame"')
            self.end_headers()
            for i in range(3):
                body = _jpeg(40 * (i + 1))
                head = f"--frame\r\nContent-Type: image/jpeg\r\nX-Timestamp: {now - 0.3 + i}\r\n"
                if self.path == "/lengths":
                    head += f"Content-Length: {len(body)}\r\n"
                self.wfile.write(head.encode() + b"\r\n" + body + b"\r\n")
            self.wfile.write(b"--frame--\r\n")

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), H)
    t = threading.Thread(target=httpd.serve_forever, daemon=True)
    t.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}", now
    httpd.shutdown()
    httpd.server_close()


@pytest.mark.parametrize("path", ["/lengths", "/bare"])
def test_the_reader_keeps_each_parts_timestamp(server, path):
    url, now = server
    r = MjpegReader(url + path)
    r.open()
    parts = [r.read() for _ in range(4)]
    assert parts[3] is None and not r.is_open  # the closing boundary ends the stream
    for i, p in enumerate(parts[:3]):
        assert p.image.shape == (24, 32, 3)
        assert abs(int(p.image.mean()) - 40 * (i + 1)) <= 2
        assert p.header_float("X-Timestamp") == pytest.approx(now - 0.3 + i, abs=1e-5)


def test_a_stream_source_gives_the_stream_exposure_and_the_latency(server):
    url, now = server
    src = StreamSource(url + "/lengths")
    src.open()
    try:
        assert src.read() is not None
        exposed, how = src.last_exposure()
        # X-Timestamp 0.3 s before it was sent, on this machine's monotonic clock
        assert how == "stream" and 0.25 < time.monotonic() - exposed < 5.0
        assert src.latency_s > 0.25
        frame = Frame(np.zeros((2, 2, 3), np.uint8), time.monotonic(), 0, "s",
                      *_exposure(src, time.monotonic()))
        assert frame.exposure == "stream" and frame.exposed < frame.timestamp - 0.25
        assert src.read() is not None  # +0.7 s: in the future, a clock not believed
        assert src.last_exposure() is None and src._exposures.rejected == 1
    finally:
        src.close()


def test_an_answer_that_is_no_multipart_is_left_to_ffmpeg(server):
    url, _ = server
    with pytest.raises(NotMultipart):
        MjpegReader(url + "/plain").open()


class _FakeV4L2:
    """A capture whose driver holds ``queued`` old frames; a fresh one takes 30 ms."""

    def __init__(self, queued: int) -> None:
        self.queued = queued
        self.stamp_ms = 0.0
        self.grabs = 0

    def grab(self) -> bool:
        self.grabs += 1
        if self.queued:
            self.queued -= 1
            self.stamp_ms = (time.monotonic() - 1.0) * 1000  # exposed a second ago
        else:
            time.sleep(0.03)
            self.stamp_ms = time.monotonic() * 1000
        return True

    def retrieve(self):
        return True, np.zeros((4, 4, 3), np.uint8)

    def get(self, prop):
        return self.stamp_ms if prop == cv2.CAP_PROP_POS_MSEC else 0.0

    def release(self):
        pass


def test_a_webcam_drains_the_drivers_queue_after_a_pause():
    cam = WebcamSource(0)
    cam.nominal_fps = 30.0
    cam._cap = _FakeV4L2(queued=4)
    cam._last_read = time.monotonic() - 1.0  # the reader paused: the queue is old
    assert cam.read() is not None
    exposed, how = cam.last_exposure()
    assert how == "driver" and time.monotonic() - exposed < 0.2  # not one of the old four
    assert cam._cap.grabs == 5
    cam._cap.queued = 0
    assert cam.read() is not None and cam._cap.grabs == 6  # reading steadily: one grab
