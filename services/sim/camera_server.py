"""The simulated camera as a network stream: MJPEG over HTTP on loopback.

A render thread draws the world from the robot's current flange pose times
:data:`~services.sim.world.DEFAULT_MOUNT` at the configured frame rate and keeps
the newest JPEG. Endpoints:

* ``GET /stream.mjpg``: ``multipart/x-mixed-replace; boundary=frame``; each part has
  ``Content-Type: image/jpeg`` and ``Content-Length`` (plus ``X-Frame-Index``,
  ``X-Timestamp`` (Unix s, when the world was taken for the frame: its exposure) and ``X-Flange`` (the flange pose the frame was rendered
  from), which readers may ignore). ``cv2.VideoCapture(url)`` opens it.
* ``GET /frame.jpg``: one JPEG, the next frame rendered.

Frames are only rendered while someone watches (a stream client, or a ``/frame.jpg``
in the last two seconds), so an idle cell costs little CPU.
"""

from __future__ import annotations

import logging
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2

from services.geometry import matrix_to_pose
from services.sim.render import Renderer
from services.sim.world import DEFAULT_MOUNT, default_intrinsics

__all__ = ["CameraServer"]

log = logging.getLogger("gripsight.sim.camera")

_IDLE_AFTER_S = 2.0


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    allow_reuse_address = True


class CameraServer:
    """Render thread plus HTTP server.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``lock``, ``world`` and ``light_gains()``.
    host : str
    port : int
        0 for an ephemeral port.
    fps : float
        Target frame rate, 1..60.
    jpeg_quality : int
    noise_sigma : float
        Sensor noise of the renderer, grey levels.
    seed : int or None
        Seed of the sensor noise.
    """

    def __init__(self, cell, *, host: str = "127.0.0.1", port: int = 0, fps: float = 25.0,
                 jpeg_quality: int = 85, noise_sigma: float = 2.0, seed: int | None = None) -> None:
        if not 1.0 <= float(fps) <= 60.0:
            raise ValueError(f"fps must be in 1..60, got {fps!r}")
        self._cell = cell
        self.fps = float(fps)
        self.jpeg_quality = int(jpeg_quality)
        self.renderer = Renderer(default_intrinsics(), noise_sigma=noise_sigma, rng=seed)
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._meta = (0, 0.0, "")
        self._index = 0
        self._stream_clients = 0
        self._last_request = 0.0
        self._quit = threading.Event()
        self._wake = threading.Event()
        self.render_ms_total = 0.0
        self.frames_rendered = 0
        outer = self

        class Handler(BaseHTTPRequestHandler):
            timeout = 10.0  # a client that stops reading is dropped, not waited for
            server_version = "GripsightSimCamera/1.0"

            def log_message(self, fmt, *args):
                log.debug("camera http: " + fmt, *args)

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path == "/stream.mjpg":
                    outer._serve_stream(self)
                elif path == "/frame.jpg":
                    outer._serve_frame(self)
                else:
                    self.send_error(404, f"no such endpoint {path!r}; use /stream.mjpg or /frame.jpg")

        self._httpd = _Server((host, int(port)), Handler)
        self.host, self.port = self._httpd.server_address[:2]
        self._threads: list[threading.Thread] = []

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/stream.mjpg"

    # --- life cycle --------------------------------------------------------------------

    def start(self) -> None:
        for target, name in ((self._render_loop, "sim-camera-render"),
                             (self._serve_http, "sim-camera-http")):
            t = threading.Thread(target=target, name=name, daemon=True)
            t.start()
            self._threads.append(t)
        log.info("camera stream at %s (%.1f fps)", self.url, self.fps)

    def _serve_http(self) -> None:
        self._httpd.serve_forever(poll_interval=0.05)  # shutdown() waits up to one interval

    def stop(self) -> None:
        self._quit.set()
        self._wake.set()
        with self._cond:
            self._cond.notify_all()
        self._httpd.shutdown()
        self._httpd.server_close()
        for t in self._threads:
            t.join(2.0)

    # --- rendering ---------------------------------------------------------------------

    def _watched(self) -> bool:
        return self._stream_clients > 0 or time.monotonic() - self._last_request < _IDLE_AFTER_S

    def render_once(self) -> bytes:
        """Render and encode one frame from the current state; returns the JPEG."""
        with self._cell.lock:
            world = self._cell.world.copy()
            exposed = time.time()  # the instant the picture shows: X-Timestamp
            gains = self._cell.light_gains()  # exposure, white balance, AWB now
        t_flange = world.T_base_flange
        t0 = time.perf_counter()
        img = self.renderer.render(world, t_flange @ DEFAULT_MOUNT, gains=gains)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise RuntimeError("JPEG encoding failed")
        self.render_ms_total += (time.perf_counter() - t0) * 1e3
        self.frames_rendered += 1
        flange = " ".join(f"{v:.3f}" for v in matrix_to_pose(t_flange).as_tuple())
        data = buf.tobytes()
        with self._cond:
            self._index += 1
            self._jpeg, self._meta = data, (self._index, exposed, flange)
            self._cond.notify_all()
        return data

    def _render_loop(self) -> None:
        period = 1.0 / self.fps
        next_t = time.monotonic()
        while not self._quit.is_set():
            if not self._watched():
                self._wake.wait(0.2)
                self._wake.clear()
                next_t = time.monotonic()
                continue
            try:
                self.render_once()
            except Exception:  # the camera must keep streaming
                log.exception("camera: render failed")
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:  # fell behind: drop the lost slots instead of bursting
                next_t = time.monotonic()
            elif delay > 0:
                self._quit.wait(delay)

    def wait_frame(self, after: int, timeout: float) -> tuple[bytes | None, tuple]:
        """The newest JPEG with an index above ``after`` (or None after ``timeout``)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._index <= after and not self._quit.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None, self._meta
                self._cond.wait(left)
            return self._jpeg, self._meta

    # --- HTTP --------------------------------------------------------------------------

    def _serve_frame(self, h: BaseHTTPRequestHandler) -> None:
        self._last_request = time.monotonic()
        self._wake.set()
        jpeg, (idx, ts, flange) = self.wait_frame(self._index, 2.0)
        if jpeg is None:
            h.send_error(503, "no frame rendered within 2 s")
            return
        h.send_response(200)
        h.send_header("Content-Type", "image/jpeg")
        h.send_header("Content-Length", str(len(jpeg)))
        h.send_header("Cache-Control", "no-cache")
        h.send_header("X-Frame-Index", str(idx))
        h.send_header("X-Timestamp", f"{ts:.6f}")
        h.send_header("X-Flange", flange)
        h.end_headers()
        try:
            h.wfile.write(jpeg)
        except OSError:
            pass

    def _serve_stream(self, h: BaseHTTPRequestHandler) -> None:
        h.send_response(200)
        h.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
        h.send_header("Cache-Control", "no-cache, private")
        h.send_header("Pragma", "no-cache")
        h.end_headers()
        with self._cond:
            self._stream_clients += 1
        self._wake.set()
        log.info("camera: stream client %s:%d connected", *h.client_address[:2])
        last = 0
        try:
            while not self._quit.is_set():
                jpeg, (idx, ts, flange) = self.wait_frame(last, 1.0)
                if jpeg is None:
                    continue
                last = idx
                head = (f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n"
                        f"X-Frame-Index: {idx}\r\nX-Timestamp: {ts:.6f}\r\nX-Flange: {flange}\r\n\r\n")
                h.wfile.write(head.encode("ascii") + jpeg + b"\r\n")
                h.wfile.flush()
        except OSError:  # the client went away (broken pipe, reset, timeout)
            pass
        finally:
            with self._cond:
                self._stream_clients -= 1
            log.info("camera: stream client %s:%d gone", *h.client_address[:2])

    def stats(self) -> dict:
        n = self.frames_rendered
        return {"frames_rendered": n, "stream_clients": self._stream_clients,
                "mean_render_encode_ms": round(self.render_ms_total / n, 3) if n else None,
                "fps": self.fps}
