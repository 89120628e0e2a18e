"""The vision worker: identification on the newest camera frame, in its own QThread.

    [frame provider: latest() -> Frame | None] --newest, when idle--> [IdentifyWorker]
        --identified(VisionResult)--> GUI (overlays, readout, pick)
        --errored(str)-------------> log

The worker never queues frames: each time it is idle it asks the provider for the newest
frame and, if that frame is new, identifies the current model set in it. Frames that
arrive while it works are skipped (latest-frame-wins), so a slow identification lowers
the vision rate, never the camera pane's, and results are never stale by more than one
identification.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from PySide6 import QtCore

from services.vision.features import DetectorSettings
from services.vision.identify import Identifier
from services.vision.models import Model
from services.vision.results import Identification

__all__ = ["VisionResult", "IdentifyWorker", "start_vision", "stop_vision"]


@dataclass(frozen=True)
class VisionResult:
    """One identified frame, as it crosses to the GUI thread.

    Attributes
    ----------
    frame : Frame
        The frame identification ran on (``image`` (H, W, 3) uint8 BGR, ``timestamp``,
        ``seq``, ``source``).
    identification : Identification
    elapsed_ms : float
        Wall time of the identification, milliseconds (0 when not measured).
    models : tuple of Model
        The model set it ran with (the overlays take the crops from here).
    """

    frame: Any
    identification: Identification
    elapsed_ms: float = 0.0
    models: tuple[Model, ...] = ()

    def model(self, name: str) -> Model | None:
        return next((m for m in self.models if m.name == name), None)


class IdentifyWorker(QtCore.QObject):
    """Identifies models in the newest frame of a provider, whenever it is idle.

    Parameters
    ----------
    frame_provider : callable
        Returns the newest Frame (with ``.image`` and ``.seq``) or None; called from the
        worker thread, so it must be thread-safe (the capture worker's ``latest`` is).
    detector : DetectorSettings, keyword-only
        For frames and models alike (default: SURF with its default parameters).
    idle_poll_s : float, keyword-only
        How long the worker waits before asking again when there is no new frame.
    max_rate_hz : float or None, keyword-only
        At most this many identifications a second (None: as fast as it can).
    isolate : bool, keyword-only
        Run identification in a child process (services.vision.remote) so that it does
        not contend with the GUI thread for the GIL; the console uses this.
    parent : QObject, optional
        Must be None if the worker is moved to a thread.

    Notes
    -----
    ``set_models``, ``set_back_projections`` and ``stop`` are thread-safe; everything
    else runs in the worker thread. The :class:`Identifier` is built in that thread
    and never shared.
    """

    identified = QtCore.Signal(object)    # VisionResult
    errored = QtCore.Signal(str)
    rate_changed = QtCore.Signal(float)   # identifications per second, about once a second
    finished = QtCore.Signal()

    def __init__(self, frame_provider: Callable[[], Any], *,
                 detector: DetectorSettings | None = None,
                 idle_poll_s: float = 0.005, isolate: bool = False,
                 max_rate_hz: float | None = None,
                 parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self._isolate = bool(isolate)
        if max_rate_hz is not None and not (max_rate_hz > 0):
            raise ValueError(f"max_rate_hz must be > 0 or None, got {max_rate_hz!r}")
        self._min_period_s = 1.0 / max_rate_hz if max_rate_hz else 0.0
        if not callable(frame_provider):
            raise TypeError(f"frame_provider must be callable, got {type(frame_provider).__name__}")
        detector = DetectorSettings() if detector is None else detector
        if not isinstance(detector, DetectorSettings):
            raise TypeError(f"detector must be DetectorSettings, got {type(detector).__name__}")
        if not (idle_poll_s > 0):
            raise ValueError(f"idle_poll_s must be > 0, got {idle_poll_s!r}")
        self._provider = frame_provider
        self._detector = detector
        self._idle_poll_s = float(idle_poll_s)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._models: tuple[Model, ...] = ()
        self._models_version = 0
        self._back_projections = False
        self.frames_processed = 0
        self.frames_skipped = 0   # frames the provider produced that were never processed
        self.rate_hz = 0.0
        self.last_seq: int | None = None

    # --- thread-safe controls -----------------------------------------------------------
    def set_models(self, models: Sequence[Model]) -> None:
        """Use this model set from the next frame on (names must be unique)."""
        models = tuple(models)
        for m in models:
            if not isinstance(m, Model):
                raise TypeError(f"models must be Model objects, got {type(m).__name__}")
        names = [m.name for m in models]
        if len(set(names)) != len(names):
            raise ValueError(f"model names must be unique, got {names}")
        with self._lock:
            self._models = models
            self._models_version += 1

    def models(self) -> tuple[Model, ...]:
        with self._lock:
            return self._models

    def set_back_projections(self, on: bool) -> None:
        """Also compute each model's back-projection image (for the heat map)."""
        with self._lock:
            self._back_projections = bool(on)

    def stop(self) -> None:
        """Ask the loop to end after the current frame."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # --- the loop (worker thread) -------------------------------------------------------
    @QtCore.Slot()
    def run(self) -> None:
        try:
            self._loop()
        except Exception as exc:  # the loop boundary: report, never kill the thread silently
            self.errored.emit(f"vision worker stopped: {type(exc).__name__}: {exc}")
        finally:
            self.finished.emit()

    def _loop(self) -> None:
        if not self._isolate:
            self._loop_with(Identifier((), detector=self._detector))
            return
        from services.vision.remote import RemoteIdentifier

        remote = RemoteIdentifier(self._detector)
        try:
            self._loop_with(remote)
        finally:
            remote.close()

    def _loop_with(self, identifier) -> None:
        version = -1
        last_error = ""
        t_rate, n_rate = time.monotonic(), 0
        while not self._stop.is_set():
            try:
                frame = self._provider()
            except Exception as exc:
                frame = None
                last_error = self._report(f"frame provider: {type(exc).__name__}: {exc}",
                                          last_error)
            seq = getattr(frame, "seq", None) if frame is not None else None
            if frame is None or seq == self.last_seq:
                self._stop.wait(self._idle_poll_s)
                continue
            if self.last_seq is not None and isinstance(seq, int) and seq > self.last_seq + 1:
                self.frames_skipped += seq - self.last_seq - 1
            self.last_seq = seq
            with self._lock:
                models, want_bp = self._models, self._back_projections
                new_version = self._models_version
            try:
                if new_version != version:
                    identifier.set_models(models)
                    version = new_version
                t0 = time.perf_counter()
                ident = identifier.identify(frame.image, back_projections=want_bp)
                elapsed = (time.perf_counter() - t0) * 1e3
            except Exception as exc:
                last_error = self._report(f"identification failed on frame {seq}: "
                                          f"{type(exc).__name__}: {exc}", last_error)
                continue
            last_error = ""
            self.frames_processed += 1
            self.identified.emit(VisionResult(frame, ident, elapsed, models))
            if self._min_period_s > 0:
                # the rate cap leaves CPU to the camera pane (two cores are shared with it)
                self._stop.wait(max(0.0, self._min_period_s - elapsed / 1e3))
            n_rate += 1
            now = time.monotonic()
            if now - t_rate >= 1.0:
                self.rate_hz = n_rate / (now - t_rate)
                self.rate_changed.emit(self.rate_hz)
                t_rate, n_rate = now, 0

    def _report(self, message: str, last: str) -> str:
        # The same failure on every frame is said once, until a frame succeeds.
        if message != last:
            self.errored.emit(message)
        return message


def start_vision(frame_provider: Callable[[], Any], *,
                 detector: DetectorSettings | None = None,
                 models: Sequence[Model] = (),
                 idle_poll_s: float = 0.005,
                 isolate: bool = False,
                 max_rate_hz: float | None = None) -> tuple[QtCore.QThread, IdentifyWorker]:
    """Build an :class:`IdentifyWorker`, move it to a new QThread and start it.

    Returns
    -------
    (QThread, IdentifyWorker)
        Pass both to :func:`stop_vision`.
    """
    worker = IdentifyWorker(frame_provider, detector=detector, idle_poll_s=idle_poll_s,
                            isolate=isolate, max_rate_hz=max_rate_hz)
    worker.set_models(models)
    thread = QtCore.QThread()
    thread.setObjectName("vision")
    worker.moveToThread(thread)
    thread.started.connect(worker.run)
    worker.finished.connect(thread.quit)
    thread.start()
    return thread, worker


def stop_vision(thread: QtCore.QThread, worker: IdentifyWorker, *,
                timeout_s: float = 5.0) -> bool:
    """Stop the loop, quit the thread and wait for it. True when it ended in time."""
    worker.stop()
    thread.quit()
    return bool(thread.wait(int(timeout_s * 1000)))
