"""The vision worker: newest frame only, never a queue; errors reported; clean stop."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from PySide6 import QtCore

from services.vision.features import DetectorSettings
from services.vision.models import teach
from services.vision_worker import IdentifyWorker, VisionResult, start_vision, stop_vision


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    timestamp: float
    seq: int
    source: str = "test"


def _scene(seed: int = 0) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """A grey table with one textured yellowish patch; returns (image, patch box)."""
    rng = np.random.default_rng(seed)
    img = np.full((480, 640, 3), (70, 72, 75), np.uint8)
    small = rng.integers(0, 256, (15, 20), dtype=np.uint8)
    g = cv2.GaussianBlur(cv2.resize(small, (160, 120), interpolation=cv2.INTER_NEAREST),
                         (3, 3), 0).astype(np.float32)
    img[100:220, 200:360] = np.stack([g * 0.2, g * 0.85, g * 0.95], -1).astype(np.uint8)
    return img, (200, 100, 160, 120)


class FastCamera:
    """A camera producing frames at ``rate_hz`` (far faster than vision), until frozen."""

    def __init__(self, image: np.ndarray, rate_hz: float = 1000.0) -> None:
        self.image = image
        self.rate_hz = rate_hz
        self.t0 = time.monotonic()
        self.frozen_seq: int | None = None
        self.calls = 0
        self._lock = threading.Lock()

    def seq_now(self) -> int:
        if self.frozen_seq is not None:
            return self.frozen_seq
        return int((time.monotonic() - self.t0) * self.rate_hz)

    def latest(self) -> Frame:
        with self._lock:
            self.calls += 1
        seq = self.seq_now()
        return Frame(self.image, self.t0 + seq / self.rate_hz, seq)

    def freeze(self) -> int:
        self.frozen_seq = self.seq_now()
        return self.frozen_seq


class Receiver(QtCore.QObject):
    """Collects results in the GUI thread (a QObject slot: a queued connection)."""

    def __init__(self) -> None:
        super().__init__()
        self.results: list[VisionResult] = []
        self.errors: list[str] = []
        self.threads: set = set()

    @QtCore.Slot(object)
    def on_result(self, r) -> None:
        self.threads.add(threading.get_ident())
        self.results.append(r)

    @QtCore.Slot(str)
    def on_error(self, m) -> None:
        self.errors.append(m)


def _start(provider, models=()):
    thread, worker = start_vision(provider, detector=DetectorSettings.of("SURF"), models=models)
    rx = Receiver()
    worker.identified.connect(rx.on_result)
    worker.errored.connect(rx.on_error)
    return thread, worker, rx


def test_worker_takes_only_the_newest_frame_and_never_queues(qtbot):
    image, box = _scene()
    model = teach(image, box, name="patch", detector=DetectorSettings.of("SURF"))
    cam = FastCamera(image)
    thread, worker, rx = _start(cam.latest, [model])
    try:
        qtbot.waitUntil(lambda: len(rx.results) >= 4, timeout=10000)
        frozen = cam.freeze()
        n_at_freeze = worker.frames_processed
        # the frozen frame comes through however busy the machine is, then nothing more
        qtbot.waitUntil(lambda: rx.results[-1].frame.seq == frozen, timeout=10000)
        qtbot.wait(300)  # several identification times
        after = worker.frames_processed - n_at_freeze
    finally:
        assert stop_vision(thread, worker)
    qtbot.wait(20)  # deliver what was emitted before the stop
    seqs = [r.frame.seq for r in rx.results]
    assert seqs == sorted(set(seqs)), "each frame at most once, in order"
    # 1000 frames/s against ~10-100 ms per identification: most frames are skipped
    assert worker.frames_skipped > 5 * worker.frames_processed
    # while the camera ran, each result skipped frames (the frozen frame, last, may
    # follow the one in hand when the camera stopped)
    assert all(b - a > 1 for a, b in zip(seqs[:-1], seqs[1:-1], strict=False))
    # no backlog: once the camera stops, at most the frame in hand and the frozen one follow
    assert after <= 2
    assert seqs[-1] == frozen
    assert rx.threads == {threading.get_ident()}, "results are delivered in the GUI thread"
    r = rx.results[-1]
    assert r.models == (model,)
    assert [d.model_name for d in r.identification.accepted] == ["patch"]
    assert thread.isFinished()


def test_set_models_takes_effect_on_later_frames(qtbot):
    image, box = _scene()
    model = teach(image, box, name="patch", detector=DetectorSettings.of("SURF"))
    cam = FastCamera(image, rate_hz=200.0)
    thread, worker, rx = _start(cam.latest)
    try:
        qtbot.waitUntil(lambda: len(rx.results) >= 1, timeout=5000)
        assert rx.results[0].identification.detections == ()
        assert len(rx.results[0].identification.frame_features) > 50, "keypoints without models"
        worker.set_models([model])
        qtbot.waitUntil(lambda: rx.results[-1].models == (model,)
                        and bool(rx.results[-1].identification.accepted), timeout=5000)
    finally:
        assert stop_vision(thread, worker)


def test_errors_are_reported_once_and_the_loop_goes_on(qtbot):
    image, _ = _scene()
    state = {"n": 0}
    connected = threading.Event()

    def provider():
        if not connected.is_set():
            return None
        state["n"] += 1
        n = state["n"]
        if n < 5:
            raise OSError("camera unplugged")
        if n < 10:
            return Frame(np.zeros((4, 4), np.float32), 0.0, n)  # not a BGR uint8 frame
        return Frame(image, 0.0, n)

    thread, worker, rx = _start(provider)
    connected.set()
    try:
        qtbot.waitUntil(lambda: len(rx.results) >= 1, timeout=5000)
    finally:
        assert stop_vision(thread, worker)
    qtbot.wait(20)
    assert sum("camera unplugged" in e for e in rx.errors) == 1, rx.errors
    bad = [e for e in rx.errors if "identification failed" in e]
    assert len(bad) == 5 and "(4, 4)" in bad[0], rx.errors  # each frame is a new message
    assert rx.results[0].frame.seq >= 10


def test_stop_ends_the_thread_promptly_even_while_idle(qtbot):
    thread, worker, rx = _start(lambda: None)
    qtbot.wait(50)
    t0 = time.monotonic()
    assert stop_vision(thread, worker)
    assert time.monotonic() - t0 < 1.0
    assert thread.isFinished() and rx.results == []


def test_bad_arguments_are_typed_errors():
    with pytest.raises(TypeError, match="callable"):
        IdentifyWorker(42)
    w = IdentifyWorker(lambda: None)
    with pytest.raises(TypeError, match="Model"):
        w.set_models(["yellow clip"])


def test_isolated_worker_identifies_in_a_child_process_and_respects_the_rate_cap(qtbot):
    import time as _time

    import numpy as _np

    from services.camera.frame import Frame
    from services.vision_worker import start_vision, stop_vision

    img = _np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=_np.uint8)
    n = [0]

    def provider():
        n[0] += 1
        return Frame(img, _time.monotonic(), n[0], "test")

    thread, worker = start_vision(provider, isolate=True, max_rate_hz=4.0)
    got = []
    worker.identified.connect(got.append)
    try:
        qtbot.waitUntil(lambda: len(got) >= 1, timeout=20000)   # the child has started
        first = len(got)
        t0 = _time.monotonic()
        qtbot.wait(2000)
        rate = (len(got) - first) / (_time.monotonic() - t0)
        assert 0 < rate <= 4.0 * 1.25, rate
    finally:
        assert stop_vision(thread, worker)
