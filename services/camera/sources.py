"""Where frames come from: a webcam, a network stream, a video file or a folder of images.

All four meet one small interface, :class:`FrameSource`; :func:`source_for` picks one
from the settings' ``camera.source`` text and :func:`open_source` opens it. A source is
used from one thread at a time (the capture worker's); only :meth:`FrameSource.interrupt`
may be called from another.

Files and folders are paced: ``read`` returns frames at the file's frame rate (or the
folder's ``fps``), so they play like a camera. Live sources return as fast as the
device delivers.

Exposure times. A live source may know when its last frame was exposed: after ``read``,
``last_exposure()`` gives ``(monotonic s, how)`` or None. A stream gives the part's
``X-Timestamp`` (:mod:`services.camera.mjpeg`), a webcam the V4L2 buffer timestamp;
``latency_s`` is the source's measured delay from exposure to arrival, which the
capture worker subtracts from the arrival time of a frame without its own timestamp.
"""

from __future__ import annotations

import collections
import math
import os
import re
import statistics
import threading
import time
from pathlib import Path
from typing import Protocol, runtime_checkable

import cv2
import numpy as np

from services.camera.frame import as_bgr
from services.camera.mjpeg import MjpegReader, NotMultipart, unix_to_monotonic

__all__ = ["CameraError", "FrameSource", "WebcamSource", "StreamSource", "VideoFileSource",
           "ImageFolderSource", "IMAGE_SUFFIXES", "source_for", "open_source"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm")
_URL = re.compile(r"^(https?|rtsps?)://\S+$", re.IGNORECASE)
_DEFAULT_FILE_FPS = 25.0


class CameraError(ValueError):
    """A frame source that cannot be made or opened; the message names the source."""


@runtime_checkable
class FrameSource(Protocol):
    """What the capture worker needs from a camera.

    ``open`` raises :class:`CameraError` and does nothing when already open; ``read``
    returns an (H, W, 3) uint8 BGR image or None when no frame came (stream lost, end
    of a file that does not loop); ``close`` may be called at any time, repeatedly.
    """

    description: str
    nominal_fps: float  # frames per second the source claims; 0 when unknown

    def open(self) -> None: ...

    def read(self) -> np.ndarray | None: ...

    def close(self) -> None: ...

    def interrupt(self) -> None: ...


class _Pacer:
    """Hands out frame times ``1/fps`` apart; a wait can be cut short from another thread."""

    def __init__(self, fps: float) -> None:
        self.period = 1.0 / fps
        self._due: float | None = None
        self._wake = threading.Event()

    def wait(self) -> bool:
        """Sleep until the next frame is due; False when interrupted."""
        now = time.monotonic()
        if self._due is None or now - self._due > self.period:
            self._due = now  # first frame, or fell behind: do not burst to catch up
        delay = self._due - now
        self._due += self.period
        if delay > 0 and self._wake.wait(delay):
            self._wake.clear()
            return False
        return True

    def reset(self) -> None:
        self._due = None

    def interrupt(self) -> None:
        self._wake.set()


#: An exposure time more than this before its frame's arrival is not believed, s.
MAX_BELIEVED_LATENCY_S = 10.0


class _Exposures:
    """The last frame's exposure time and the measured latency of a live source."""

    def __init__(self) -> None:
        self._last: tuple[float, str] | None = None
        self._lat: collections.deque[float] = collections.deque(maxlen=51)
        self.rejected = 0  # timestamps not believed (a clock far off this machine's)

    def clear_last(self) -> None:
        self._last = None

    def record(self, exposed: float | None, received: float, how: str) -> None:
        """Keep ``exposed`` (monotonic s) if it is plausible for a frame received then."""
        if exposed is None or not math.isfinite(exposed):
            self._last = None
            return
        lat = received - exposed
        if not -0.05 <= lat <= MAX_BELIEVED_LATENCY_S:
            self._last = None
            self.rejected += 1
            return
        self._lat.append(max(lat, 0.0))
        self._last = (min(exposed, received), how)

    def last(self) -> tuple[float, str] | None:
        return self._last

    @property
    def latency_s(self) -> float:
        return statistics.median(self._lat) if self._lat else 0.0


class _CaptureSource:
    """Shared life cycle of the sources read through ``cv2.VideoCapture``."""

    description = ""
    nominal_fps = 0.0

    def __init__(self) -> None:
        self._cap: cv2.VideoCapture | None = None
        self._exposures = _Exposures()

    def last_exposure(self) -> tuple[float, str] | None:
        """``(monotonic s, how)`` of the last frame read, or None when unknown."""
        return self._exposures.last()

    @property
    def latency_s(self) -> float:
        """Median measured delay from exposure to arrival, s (0 before any)."""
        return self._exposures.latency_s

    @property
    def is_open(self) -> bool:
        return self._cap is not None

    def close(self) -> None:
        cap, self._cap = self._cap, None
        if cap is not None:
            cap.release()

    def interrupt(self) -> None:
        pass

    def _grab(self) -> np.ndarray | None:
        if self._cap is None:
            return None
        ok, img = self._cap.read()
        if not ok or img is None or img.size == 0:
            return None
        return as_bgr(img)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.description}>"


class WebcamSource(_CaptureSource):
    """A V4L2 camera, ``/dev/video<index>``.

    Parameters
    ----------
    index : int
        Device number.
    width, height : int, optional, keyword-only
        Resolution to ask the driver for.
    """

    def __init__(self, index: int, *, width: int | None = None, height: int | None = None):
        super().__init__()
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise CameraError(f"webcam index must be a non-negative integer, got {index!r}")
        self.index = index
        self.device = f"/dev/video{index}"
        self.size = (width, height)
        self.description = f"camera {index}"

    def open(self) -> None:
        if self._cap is not None:
            return
        if not os.path.exists(self.device):
            raise CameraError(f"camera {self.index} did not open: no device {self.device}")
        cap = cv2.VideoCapture(self.index, cv2.CAP_V4L2)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"camera {self.index} did not open: {self.device} exists but "
                              "V4L2 refused it (in use, no permission, or not a capture device)")
        w, h = self.size
        if w and h:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
        # V4L2 queues several buffers: ask for one, and drain what is queued anyway
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.nominal_fps = float(fps) if math.isfinite(fps) and fps > 0 else 0.0
        self._cap = cap
        self._last_read = 0.0
        self.drain()

    def drain(self, *, most: int = 8) -> int:
        """Throw away the frames the driver has queued: grab until a grab has to wait
        for the camera (half a frame period), at most ``most`` times. Returns how many
        were grabbed."""
        if self._cap is None:
            return 0
        period = 1.0 / self.nominal_fps if self.nominal_fps else 1.0 / 30.0
        grabbed = 0
        while grabbed < most:
            t0 = time.monotonic()
            if not self._cap.grab():
                break
            grabbed += 1
            if time.monotonic() - t0 > period / 2:
                break  # that one was exposed after the drain began
        return grabbed

    def read(self) -> np.ndarray | None:
        if self._cap is None:
            return None
        period = 1.0 / self.nominal_fps if self.nominal_fps else 1.0 / 30.0
        if time.monotonic() - self._last_read > 2 * period:
            self.drain()  # the reader paused: what is queued is old
            ok = True
        else:
            ok = self._cap.grab()
        img = None
        if ok:
            ok, img = self._cap.retrieve()
        now = time.monotonic()
        self._last_read = now
        if not ok or img is None or img.size == 0:
            self._exposures.clear_last()
            return None
        # V4L2's buffer timestamp, CLOCK_MONOTONIC in ms (0 when the driver gives none)
        ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        self._exposures.record(ms / 1000.0 if ms and ms > 0 else None, now, "driver")
        return as_bgr(img)


class StreamSource(_CaptureSource):
    """A network stream (MJPEG over HTTP, RTSP, ...) read with FFmpeg.

    Parameters
    ----------
    url : str
        ``http://``, ``https://``, ``rtsp://`` or ``rtsps://`` address.
    open_timeout_s, read_timeout_s : float, keyword-only
        FFmpeg gives up connecting, or waiting for the next frame, after this long. The
        read timeout also bounds how long a capture worker on a stalled stream takes
        to notice a stop request.
    """

    def __init__(self, url: str, *, open_timeout_s: float = 3.0, read_timeout_s: float = 1.0):
        super().__init__()
        if not _URL.match(url or ""):
            raise CameraError(f"not a stream URL (http://, https://, rtsp://): {url!r}")
        self.url = url
        self.open_timeout_s = float(open_timeout_s)
        self.read_timeout_s = float(read_timeout_s)
        self.description = url
        self._mjpeg: MjpegReader | None = None

    @property
    def is_open(self) -> bool:
        return self._cap is not None or self._mjpeg is not None

    def close(self) -> None:
        reader, self._mjpeg = self._mjpeg, None
        if reader is not None:
            reader.close()
        super().close()

    def interrupt(self) -> None:
        reader = self._mjpeg
        if reader is not None:
            reader.close()  # a blocked read returns at once

    def open(self) -> None:
        if self.is_open:
            return
        if self.url.lower().startswith(("http://", "https://")):
            reader = MjpegReader(self.url, open_timeout_s=self.open_timeout_s,
                                 read_timeout_s=self.read_timeout_s)
            try:
                reader.open()
            except NotMultipart:
                pass  # not MJPEG: FFmpeg may read it
            except OSError as exc:
                raise CameraError(f"stream {self.url} did not open: {exc}") from None
            else:
                self._mjpeg = reader
                self.nominal_fps = 0.0
                return
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(self.open_timeout_s * 1000),
                  cv2.CAP_PROP_READ_TIMEOUT_MSEC, int(self.read_timeout_s * 1000)]
        cap = cv2.VideoCapture(self.url, cv2.CAP_FFMPEG, params)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"stream {self.url} did not open: no answer within "
                              f"{self.open_timeout_s:g} s, or not a video stream FFmpeg can read")
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.nominal_fps = float(fps) if math.isfinite(fps) and 0 < fps < 1000 else 0.0
        self._cap = cap

    def read(self) -> np.ndarray | None:
        reader = self._mjpeg
        if reader is None:
            return self._grab()  # FFmpeg keeps no part headers: arrival time only
        for _ in range(4):  # a part that does not decode is skipped, not a lost stream
            part = reader.read()
            if part is None:
                self._exposures.clear_last()
                return None
            if part.image is not None:
                ts = part.header_float("X-Timestamp")
                self._exposures.record(None if ts is None else unix_to_monotonic(ts),
                                       part.received, "stream")
                return as_bgr(part.image)
        self._exposures.clear_last()
        return None


class VideoFileSource(_CaptureSource):
    """A video file played at its own frame rate, looping by default.

    Parameters
    ----------
    path : str or Path
    loop : bool
        Start again at the end; otherwise ``read`` returns None and ``at_end`` is True.
    """

    def __init__(self, path, loop: bool = True):
        super().__init__()
        self.path = Path(path)
        self.loop = bool(loop)
        self.at_end = False
        self.description = f"video {self.path.name}"
        self._pacer: _Pacer | None = None

    def _open_capture(self) -> cv2.VideoCapture:
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"video file {self.path} did not open: not a video OpenCV "
                              "can decode")
        return cap

    def open(self) -> None:
        if self._cap is not None:
            return
        if not self.path.is_file():
            raise CameraError(f"video file {self.path} does not exist")
        cap = self._open_capture()
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.nominal_fps = float(fps) if math.isfinite(fps) and 0 < fps <= 1000 \
            else _DEFAULT_FILE_FPS
        self._pacer = _Pacer(self.nominal_fps)
        self.at_end = False
        self._cap = cap

    def read(self) -> np.ndarray | None:
        if self._cap is None or self.at_end:
            return None
        if self._pacer is not None and not self._pacer.wait():
            return None  # interrupted: the worker is stopping
        img = self._grab()
        if img is None and self.loop:
            # seeking to frame 0 is unreliable across containers: open the file again
            self._cap.release()
            self._cap = self._open_capture()
            img = self._grab()
        if img is None and not self.loop:
            self.at_end = True
        return img

    def interrupt(self) -> None:
        if self._pacer is not None:
            self._pacer.interrupt()


class ImageFolderSource:
    """The images of a folder, in name order, played at ``fps`` and looped.

    Parameters
    ----------
    folder : str or Path
    fps : float, keyword-only
        Images per second, in (0, 120].
    loop : bool, keyword-only

    Raises
    ------
    CameraError
        If the folder does not exist or holds no image (by suffix, see
        :data:`IMAGE_SUFFIXES`).
    """

    def __init__(self, folder, *, fps: float = 10.0, loop: bool = True):
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise CameraError(f"image folder {self.folder} does not exist")
        if not (math.isfinite(fps) and 0 < fps <= 120):
            raise CameraError(f"image folder fps must be in (0, 120], got {fps!r}")
        self.files = sorted(p for p in self.folder.iterdir()
                            if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.files:
            raise CameraError(f"no images in folder {self.folder} "
                              f"(looked for {' '.join(IMAGE_SUFFIXES)})")
        self.nominal_fps = float(fps)
        self.loop = bool(loop)
        self.at_end = False
        self.skipped: list[Path] = []  # files that would not decode
        self.description = f"images in {self.folder.name} ({len(self.files)})"
        self._pacer = _Pacer(self.nominal_fps)
        self._next = 0
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False
        self._pacer.reset()

    def interrupt(self) -> None:
        self._pacer.interrupt()

    def read(self) -> np.ndarray | None:
        if not self._open or self.at_end:
            return None
        if not self._pacer.wait():
            return None
        for _ in range(len(self.files)):
            if self._next >= len(self.files):
                if not self.loop:
                    self.at_end = True
                    return None
                self._next = 0
            path = self.files[self._next]
            self._next += 1
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if img is not None:
                return as_bgr(img)
            if path not in self.skipped:
                self.skipped.append(path)
        return None  # not one image of the folder decodes

    def __repr__(self) -> str:
        return f"<ImageFolderSource {self.folder}>"


def source_for(spec: str) -> FrameSource:
    """The source a ``camera.source`` setting names, not opened yet.

    A number is a webcam index; an ``http(s)://`` or ``rtsp(s)://`` URL a stream; an
    existing file a video; an existing folder a folder of images.

    Raises
    ------
    CameraError
        For anything else; the message names the spec.
    """
    text = str(spec).strip()
    if not text:
        raise CameraError("camera source is empty: give a webcam index, a stream URL, "
                          "a video file or an image folder")
    if text.isdigit():
        return WebcamSource(int(text))
    if _URL.match(text):
        return StreamSource(text)
    if text.lower() == "sim":
        raise CameraError("camera source 'sim' names the simulated cell; the console "
                          "resolves it to the simulator's stream URL")
    path = Path(text).expanduser()
    if path.is_file():
        return VideoFileSource(path)
    if path.is_dir():
        return ImageFolderSource(path)
    raise CameraError(f"camera source {text!r} is not a webcam index, a stream URL "
                      "(http://, https://, rtsp://), an existing video file or an image folder")


def open_source(spec: str) -> FrameSource:
    """:func:`source_for` ``spec``, opened; raises :class:`CameraError` if it will not open."""
    src = source_for(spec)
    src.open()
    return src
