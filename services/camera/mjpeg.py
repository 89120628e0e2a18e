"""An MJPEG-over-HTTP reader that keeps each part's headers (``X-Timestamp``).

FFmpeg reads ``multipart/x-mixed-replace`` streams but drops the part headers, so a
frame's exposure time, which a camera server may send as ``X-Timestamp`` (Unix
seconds, as the simulated cell's camera does), is lost and only the time the frame
arrived is known. This reader parses the multipart body itself (RFC 2046 sec. 5.1.1:
``--boundary`` lines, part headers, a blank line, the body; a ``Content-Length``
header when the server gives one, otherwise the body runs up to the next boundary)
and decodes each JPEG with OpenCV.

Qt-free and stdlib plus OpenCV only; used by :class:`services.camera.sources.StreamSource`
for ``http://`` and ``https://`` URLs, which falls back to FFmpeg when the server's
answer is not a multipart stream.
"""

from __future__ import annotations

import http.client
import socket
import time
import urllib.parse
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MjpegReader", "MjpegPart", "NotMultipart", "unix_to_monotonic"]

#: A part larger than this is not a camera frame (protects against a runaway body).
MAX_PART_BYTES = 32 * 1024 * 1024
_MAX_HEADER_LINES = 64


class NotMultipart(ValueError):
    """The server answered, but not with a multipart/x-mixed-replace stream."""


@dataclass(frozen=True)
class MjpegPart:
    """One decoded part.

    Attributes
    ----------
    image : (H, W, 3) uint8 BGR, or None when the body did not decode
    headers : dict
        The part's headers, names lower-cased.
    received : float
        ``time.monotonic()`` when the last byte of the part arrived, s.
    """

    image: np.ndarray | None
    headers: dict
    received: float

    def header_float(self, name: str) -> float | None:
        try:
            v = float(self.headers[name.lower()])
        except (KeyError, ValueError):
            return None
        return v if np.isfinite(v) else None


def unix_to_monotonic(unix_s: float) -> float:
    """A Unix time (s) on this machine's monotonic clock."""
    return unix_s - (time.time() - time.monotonic())


class MjpegReader:
    """Reads the parts of one MJPEG stream.

    Parameters
    ----------
    url : str
        ``http://`` or ``https://`` address.
    open_timeout_s, read_timeout_s : float
        Connecting, and waiting for bytes of the next part.

    Raises (from :meth:`open`)
    ------
    NotMultipart
        The answer is not ``multipart/x-mixed-replace``: the caller may try FFmpeg.
    OSError
        No connection, or an HTTP status other than 200.
    """

    def __init__(self, url: str, *, open_timeout_s: float = 3.0,
                 read_timeout_s: float = 1.0) -> None:
        self.url = url
        self.open_timeout_s = float(open_timeout_s)
        self.read_timeout_s = float(read_timeout_s)
        self._conn: http.client.HTTPConnection | None = None
        self._resp: http.client.HTTPResponse | None = None
        self._boundary = b""
        self._boundary_read = False  # a body without Content-Length ended at one
        self._closed_by_server = False  # ... at the closing one

    def open(self) -> None:
        u = urllib.parse.urlsplit(self.url)
        cls = http.client.HTTPSConnection if u.scheme.lower() == "https" else \
            http.client.HTTPConnection
        conn = cls(u.hostname or "", u.port, timeout=self.open_timeout_s)
        path = (u.path or "/") + (f"?{u.query}" if u.query else "")
        try:
            conn.request("GET", path, headers={"Accept": "multipart/x-mixed-replace"})
            resp = conn.getresponse()
        except TimeoutError:
            conn.close()
            raise OSError(f"no answer within {self.open_timeout_s:g} s") from None
        except (OSError, http.client.HTTPException) as exc:
            conn.close()
            raise OSError(f"{type(exc).__name__}: {exc}") from None
        ctype = resp.getheader("Content-Type", "") or ""
        if resp.status != 200:
            conn.close()
            raise OSError(f"HTTP {resp.status} {resp.reason}")
        if not ctype.lower().startswith("multipart/x-mixed-replace"):
            conn.close()
            raise NotMultipart(f"{self.url}: Content-Type {ctype!r}, not a multipart stream")
        boundary = ""
        for param in ctype.split(";")[1:]:
            k, _, v = param.strip().partition("=")
            if k.lower() == "boundary":
                boundary = v.strip().strip('"')
        if not boundary:
            conn.close()
            raise NotMultipart(f"{self.url}: multipart stream without a boundary ({ctype!r})")
        if conn.sock is not None:
            conn.sock.settimeout(self.read_timeout_s)
        self._conn, self._resp = conn, resp
        self._boundary = b"--" + boundary.encode("latin-1").removeprefix(b"--")

    @property
    def is_open(self) -> bool:
        return self._resp is not None

    def close(self) -> None:
        conn, self._conn, self._resp = self._conn, None, None
        if conn is not None:
            try:
                if conn.sock is not None:
                    conn.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            conn.close()

    def _line(self) -> bytes:
        resp = self._resp  # close() from another thread may clear it at any time
        if resp is None:
            raise EOFError("the stream was closed")
        line = resp.readline(65537)
        if not line:
            raise EOFError("the stream ended")
        return line

    def read(self) -> MjpegPart | None:
        """The next part, or None when the stream ended or stalled (then closed)."""
        if self._resp is None:
            return None
        if self._closed_by_server:
            self.close()
            return None
        try:
            return self._read_part()
        except (OSError, EOFError, ValueError, AttributeError, http.client.HTTPException):
            # AttributeError: the response was closed from another thread mid-read
            self.close()
            return None

    def _read_part(self) -> MjpegPart:
        b = self._boundary
        for _ in range(0 if self._boundary_read else _MAX_HEADER_LINES):  # to the boundary
            line = self._line().strip()
            if line.startswith(b):
                if line.startswith(b + b"--"):
                    raise EOFError("the stream's closing boundary")
                break
        else:
            if not self._boundary_read:
                raise ValueError("no multipart boundary where one was expected")
        self._boundary_read = False
        headers: dict[str, str] = {}
        for _ in range(_MAX_HEADER_LINES):
            line = self._line().strip()
            if not line:
                break
            name, _, value = line.decode("latin-1").partition(":")
            headers[name.strip().lower()] = value.strip()
        else:
            raise ValueError("a part with too many header lines")
        length = headers.get("content-length")
        if length is not None:
            n = int(length)
            if not 0 < n <= MAX_PART_BYTES:
                raise ValueError(f"part Content-Length {n} out of range")
            resp = self._resp
            if resp is None:
                raise EOFError("the stream was closed")
            body = resp.read(n)
            if len(body) != n:
                raise EOFError("the stream ended inside a part")
        else:
            chunks, total = [], 0
            while True:
                line = self._line()
                if line.strip().startswith(b):
                    self._closed_by_server = line.strip().startswith(b + b"--")
                    break
                chunks.append(line)
                total += len(line)
                if total > MAX_PART_BYTES:
                    raise ValueError("a part without Content-Length ran too long")
            body = b"".join(chunks).removesuffix(b"\r\n")
            self._boundary_read = True
        received = time.monotonic()
        img = cv2.imdecode(np.frombuffer(body, np.uint8), cv2.IMREAD_COLOR)
        return MjpegPart(img, headers, received)
