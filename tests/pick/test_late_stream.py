"""Views come from frames exposed after the arm stopped, even on a stream that delivers
its frames late: a relay holds every frame of the simulated camera back by 0.5 s and
keeps its ``X-Timestamp``, so a frame that *arrives* after the motion's DONE plus the
settle time was exposed while the arm still moved (or stood at view 1)."""

from __future__ import annotations

import collections
import math
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import pytest

from app.headless_pick import HeadlessCell
from services.camera.mjpeg import MjpegReader
from services.pick.sequence import DEFAULT_SETTLE_S
from tests.pick.conftest import MODEL, fast_settings

DELAY_S = 0.5


class LateRelay:
    """Reads an MJPEG stream and serves each part ``delay_s`` after it arrived."""

    def __init__(self, upstream: str, delay_s: float) -> None:
        self.delay_s = delay_s
        self._parts: collections.deque = collections.deque(maxlen=200)
        self._cond = threading.Condition()
        self._quit = threading.Event()
        self._reader = MjpegReader(upstream)
        self._reader.open()
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *a):
                pass

            def do_GET(self):
                outer._serve(self)

        self._httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self._httpd.daemon_threads = True
        self.url = f"http://127.0.0.1:{self._httpd.server_address[1]}/stream.mjpg"
        self._threads = [threading.Thread(target=self._pull, daemon=True),
                         threading.Thread(target=self._httpd.serve_forever, daemon=True)]
        for t in self._threads:
            t.start()

    def _pull(self) -> None:
        n = 0
        while not self._quit.is_set():
            part = self._reader.read()
            if part is None:
                return
            ok, buf = cv2.imencode(".jpg", part.image)
            n += 1
            with self._cond:
                self._parts.append((n, part.received, part.headers.get("x-timestamp", ""),
                                    buf.tobytes()))
                self._cond.notify_all()

    def _serve(self, h: BaseHTTPRequestHandler) -> None:
        h.send_response(200)
        h.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        h.end_headers()
        last = 0
        try:
            while not self._quit.is_set():
                with self._cond:
                    due = [p for p in self._parts if p[0] > last]
                    if not due:
                        self._cond.wait(0.2)
                        continue
                n, received, ts, jpeg = due[0]
                wait = received + self.delay_s - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
                last = n
                h.wfile.write(f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: "
                              f"{len(jpeg)}\r\nX-Timestamp: {ts}\r\n\r\n".encode() + jpeg
                              + b"\r\n")
                h.wfile.flush()
        except OSError:
            pass

    def close(self) -> None:
        self._quit.set()
        self._reader.close()
        self._httpd.shutdown()
        self._httpd.server_close()
        for t in self._threads:
            t.join(2.0)


@pytest.fixture
def late_cell(qapp, sim_cell, calibration, model):
    relay = LateRelay(sim_cell.camera_url, DELAY_S)
    cell = HeadlessCell(fast_settings(), sim_cell, calibration, [model], camera_url=relay.url)
    try:
        cell.wait_ready()
        yield cell
    finally:
        cell.close()
        relay.close()


def test_no_view_uses_a_frame_exposed_before_the_motion_ended(late_cell, sim_cell, model):
    cell = late_cell
    frame = cell.frame_after(time.monotonic())
    # the frames arrive late, and the capture knows it from the stream's X-Timestamp
    assert frame.exposure == "stream"
    assert frame.timestamp - frame.exposed >= DELAY_S - 0.05
    obj = next(o for o in sim_cell.truth()["objects"] if o["name"] == MODEL)
    res = cell.run_cycle(model, kind="measure")
    assert res.success, res.error
    m = res.measurement
    for view in (m.view1, m.view2):
        assert view.frame_age_s > DEFAULT_SETTLE_S  # exposed after DONE + settle
    # a view-2 frame exposed before the arm reached view 2 would show view 1's image:
    # no instance near the epipolar line, or a wrong position
    top = (obj["x"], obj["y"], obj["z"] + obj["height_mm"])
    assert math.dist(m.triangulation.base_mm, top) < 3.0
