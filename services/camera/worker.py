"""The capture loop: reads a :class:`FrameSource` in its own QThread, newest frame wins.

    [FrameSource] --read()--> CaptureWorker.run (QThread) --> single slot --latest()--> view
                                                           \\--frame_ready(seq)

The worker keeps exactly one frame, the newest, behind a lock: a slow consumer skips
frames, it never makes a queue grow. The view pulls with :meth:`CaptureWorker.latest`.
A source that fails or stops delivering is closed and re-opened with exponential
back-off, each time reported on ``errored``; no exception leaves the loop.

The worker's signals belong to a small QObject that stays in the thread that made the
worker (the GUI thread), even when the worker is moved to its capture thread. PySide6
(6.12) runs a plain callable slot (a lambda, a function, a method of a non-QObject such
as pytest-qt's signal blockers) in the thread of the object that owns the signal, so a
signal owned by the moved worker would run those slots in the capture thread, or never
(its event loop is busy in the loop). Owned by the stay-behind object, every slot runs
in the thread that made the worker.

The app starts and stops it with :func:`start_capture` / :func:`stop_capture`.
"""

from __future__ import annotations

import threading
import time

from PySide6 import QtCore

from services.camera.frame import Frame, as_bgr
from services.camera.sources import FrameSource, source_for

__all__ = ["CaptureWorker", "start_capture", "stop_capture"]

_FIRST_BACKOFF_S = 0.2


class _Signals(QtCore.QObject):
    """The worker's signals, owned by an object that stays where the worker was made."""

    frame_ready = QtCore.Signal(int)
    opened = QtCore.Signal(str)
    errored = QtCore.Signal(str)
    fps_measured = QtCore.Signal(float)
    finished = QtCore.Signal()


class CaptureWorker(QtCore.QObject):
    """Reads frames from ``source`` until :meth:`stop`.

    Parameters
    ----------
    source : FrameSource
        Opened or not; the worker opens it (again after a loss).
    max_fps : float, optional, keyword-only
        Publish at most this many frames per second on average (a token bucket that
        holds ``BURST_FRAMES`` frames' worth, so a source slower than the cap loses no
        frame to delivery jitter). The source is still read as fast as it delivers, so
        a live stream's buffers never fill with stale frames.
    reopen_max_s : float, keyword-only
        Longest wait between attempts to re-open a lost source.
    fps_window_s : float, keyword-only
        ``fps_measured`` is emitted once per window with the published rate.
    on_frame : callable, optional, keyword-only
        Called in the capture thread with each Frame before it is published (the
        tracker, ``services.vision.tracking.Tracker.step``); an exception it raises is
        reported on ``errored`` and the frame is still published.

    Signals (emitted in the thread that made the worker)
    -------
    frame_ready(int seq)
        Once per newly published frame.
    opened(str description), errored(str message), fps_measured(float), finished()
    """


    #: Frames the rate cap lets through back to back after a pause: a network stream
    #: delivers late frames in pairs, and a cap that spaced every pair would drop one.
    BURST_FRAMES = 2.0

    def __init__(self, source: FrameSource, *, max_fps: float | None = None,
                 reopen_max_s: float = 5.0, fps_window_s: float = 1.0,
                 on_frame=None, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        if max_fps is not None and not max_fps > 0:
            raise ValueError(f"max_fps must be positive, got {max_fps!r}")
        self.source = source
        self.max_fps = max_fps
        self.reopen_max_s = float(reopen_max_s)
        self.fps_window_s = float(fps_window_s)
        self.on_frame = on_frame
        self._lock = threading.Lock()
        self._latest: Frame | None = None
        self._stop = threading.Event()
        self._running = False
        self.frames_read = 0        # every frame the source gave
        self.frames_published = 0   # those that became latest()
        self.reopen_count = 0
        self._signals = _Signals()  # no parent: it must not move with the worker

    @property
    def frame_ready(self) -> QtCore.SignalInstance:
        return self._signals.frame_ready

    @property
    def opened(self) -> QtCore.SignalInstance:
        return self._signals.opened

    @property
    def errored(self) -> QtCore.SignalInstance:
        return self._signals.errored

    @property
    def fps_measured(self) -> QtCore.SignalInstance:
        return self._signals.fps_measured

    @property
    def finished(self) -> QtCore.SignalInstance:
        return self._signals.finished

    def latest(self) -> Frame | None:
        """The newest frame, or None before the first one. Safe from any thread."""
        with self._lock:
            return self._latest

    def stop(self) -> None:
        """Ask the loop to end; safe from any thread, returns at once."""
        self._stop.set()
        try:
            self.source.interrupt()
        except Exception:  # a source's interrupt must not break stopping
            pass

    @property
    def running(self) -> bool:
        return self._running

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()

    @QtCore.Slot()
    def run(self) -> None:
        """The loop; runs in the worker's thread until :meth:`stop`."""
        self._running = True
        try:
            self._loop()
        except Exception as exc:  # the loop boundary: report, never propagate
            self.errored.emit(f"{self.source.description}: capture stopped: "
                              f"{type(exc).__name__}: {exc}")
        finally:
            try:
                self.source.close()
            except Exception as exc:
                self.errored.emit(f"{self.source.description}: close failed: {exc}")
            self._running = False
            self.finished.emit()

    def _run_hook(self, frame: Frame) -> None:
        try:
            self.on_frame(frame)
        except Exception as exc:  # the hook's failure must not stop the camera
            self.errored.emit(f"{self.source.description}: frame {frame.seq} hook failed: "
                              f"{type(exc).__name__}: {exc}")

    def _pause(self, seconds: float) -> None:
        self._stop.wait(seconds)

    def _loop(self) -> None:
        src = self.source
        desc = src.description
        backoff = _FIRST_BACKOFF_S
        is_open = False
        seq = 0
        tokens, last_t = self.BURST_FRAMES, time.monotonic()  # the rate cap's bucket
        window_t0: float | None = None  # the window starts at a frame: rate = intervals / time
        window_n = 0
        while not self._stop.is_set():
            if not is_open:
                try:
                    src.open()
                except Exception as exc:
                    self.errored.emit(f"{exc}; trying again in {backoff:g} s")
                    self._pause(backoff)
                    backoff = min(backoff * 2.0, self.reopen_max_s)
                    continue
                is_open = True
                backoff = _FIRST_BACKOFF_S
                self.opened.emit(desc)
                window_t0, window_n = None, 0
            why = ""
            try:
                img = src.read()
            except Exception as exc:
                img, why = None, f"{type(exc).__name__}: {exc}"
            if self._stop.is_set():
                break
            if img is None:
                if getattr(src, "at_end", False):
                    self.errored.emit(f"{desc}: end of the recording")
                    break
                self.errored.emit(f"{desc}: no frame ({why or 'the source stopped delivering'})"
                                  f"; re-opening in {backoff:g} s")
                src.close()
                is_open = False
                self.reopen_count += 1
                self._pause(backoff)
                backoff = min(backoff * 2.0, self.reopen_max_s)
                continue
            self.frames_read += 1
            now = time.monotonic()
            if self.max_fps:
                tokens = min(self.BURST_FRAMES, tokens + (now - last_t) * self.max_fps)
                last_t = now
                if tokens < 1.0:
                    continue
                tokens -= 1.0
            try:
                img = as_bgr(img)
            except ValueError as exc:
                self.errored.emit(f"{desc}: frame skipped: {exc}")
                continue
            if img.flags.writeable:
                img.flags.writeable = False  # shared across threads from here on
            frame = Frame(img, now, seq, desc, *_exposure(src, now))
            seq += 1
            if self.on_frame is not None:
                self._run_hook(frame)
            with self._lock:
                self._latest = frame
            self.frames_published += 1
            self.frame_ready.emit(frame.seq)
            if window_t0 is None:
                window_t0, window_n = now, 0
            else:
                window_n += 1
                if now - window_t0 >= self.fps_window_s:
                    self.fps_measured.emit(window_n / (now - window_t0))
                    window_t0, window_n = now, 0


def _exposure(src, received: float) -> tuple[float, str]:
    """When the source's last frame was exposed (monotonic s) and how that is known."""
    try:
        known = src.last_exposure() if hasattr(src, "last_exposure") else None
    except Exception:  # a source's timestamp must not stop the capture
        known = None
    if known is not None:
        return float(known[0]), str(known[1])
    latency = float(getattr(src, "latency_s", 0.0) or 0.0)
    return received - latency, ("latency" if latency > 0 else "arrival")


def start_capture(source: FrameSource | str, *, max_fps: float | None = None,
                  reopen_max_s: float = 5.0,
                  on_frame=None) -> tuple[QtCore.QThread, CaptureWorker]:
    """Make a worker for ``source`` (a FrameSource or a ``camera.source`` spec), start it
    in a new QThread and return both; the caller connects to the worker's signals.

    The thread is started from the caller's event loop (a zero-time timer), so signals
    connected right after this call are in place before the worker's first emission;
    call it from a thread whose Qt event loop runs (the GUI thread). A worker stopped
    before that never starts.

    Raises
    ------
    CameraError
        If ``source`` is a spec that names no source (see :func:`source_for`). A source
        that exists but will not open is reported on ``errored`` and retried.
    """
    src = source_for(source) if isinstance(source, str) else source
    thread = QtCore.QThread()
    thread.setObjectName(f"capture: {src.description}")
    worker = CaptureWorker(src, max_fps=max_fps, reopen_max_s=reopen_max_s, on_frame=on_frame)
    worker.moveToThread(thread)
    thread.started.connect(worker.run)
    worker.finished.connect(thread.quit)

    def _start() -> None:
        if not worker.stop_requested:
            thread.start()

    QtCore.QTimer.singleShot(0, thread, _start)
    return thread, worker


# Threads whose stop_capture wait ran out: kept referenced until they really finish, so
# Python never destroys a running QThread (Qt aborts the process when that happens).
_STILL_STOPPING: set[tuple[QtCore.QThread, CaptureWorker]] = set()


def stop_capture(thread: QtCore.QThread, worker: CaptureWorker, *,
                 timeout_s: float = 6.0) -> bool:
    """Stop the worker and wait for its thread; True when the thread has ended.

    The loop notices the stop request between reads, within a frame period, a back-off
    wait being cut short. A read or an open blocked inside FFmpeg cannot be cut short:
    it ends at the stream's ``read_timeout_s`` (1 s) or ``open_timeout_s`` (3 s), which the
    default ``timeout_s`` covers. If the wait still runs out, the pair is kept alive
    until the thread finishes and False is returned.
    """
    worker.stop()
    thread.quit()
    if thread.wait(max(1, int(timeout_s * 1000))):
        return True
    pair = (thread, worker)
    _STILL_STOPPING.add(pair)
    thread.finished.connect(lambda: _STILL_STOPPING.discard(pair))
    return False
