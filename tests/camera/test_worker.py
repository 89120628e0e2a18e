"""Capture worker: newest frame wins, losses re-opened and reported, prompt stop."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from PySide6 import QtCore

from services.camera.sources import CameraError, ImageFolderSource
from services.camera.worker import CaptureWorker, start_capture, stop_capture


class FlakySource:
    """A source that loses its stream: ``frames_per_open`` frames, then read() -> None.

    Used to drive the worker's recovery; ``open_failures`` first opens raise, and
    ``raise_on`` makes a given read raise instead.
    """

    description = "flaky test source"
    nominal_fps = 0.0

    def __init__(self, *, frames_per_open=3, open_failures=0, raise_on=None, gap_s=0.002):
        self.frames_per_open = frames_per_open
        self.open_failures = open_failures
        self.raise_on = raise_on
        self.gap_s = gap_s
        self.opens = 0
        self.closes = 0
        self.reads = 0
        self._left = 0
        self._interrupted = threading.Event()

    def open(self):
        if self.open_failures > 0:
            self.open_failures -= 1
            raise CameraError("flaky test source did not open: simulated unplugged cable")
        self.opens += 1
        self._left = self.frames_per_open

    def read(self):
        self._interrupted.wait(self.gap_s)
        self.reads += 1
        if self.raise_on is not None and self.reads == self.raise_on:
            raise RuntimeError("driver hiccup")
        if self._left <= 0:
            return None
        self._left -= 1
        return np.full((8, 8, 3), self.reads % 256, np.uint8)

    def close(self):
        self.closes += 1

    def interrupt(self):
        self._interrupted.set()


@pytest.fixture
def capture():
    """start_capture, with stop_capture on the way out whatever the test did."""
    started = []

    def _start(source, **kw):
        thread, worker = start_capture(source, **kw)
        started.append((thread, worker))
        return thread, worker

    yield _start
    for thread, worker in started:
        assert stop_capture(thread, worker)


def test_folder_frames_arrive_newest_wins(qtbot, capture, image_folder):
    thread, worker = capture(str(image_folder))
    with qtbot.waitSignal(worker.opened, timeout=3000) as opened:
        pass
    assert opened.args == ["images in shots (4)"]
    # count with a plain slot: a live worker keeps emitting after any blocker is done
    notified = []
    worker.frame_ready.connect(notified.append)
    qtbot.waitUntil(lambda: len(notified) >= 5, timeout=3000)
    assert stop_capture(thread, worker)
    last = worker.latest()
    # one slot holding the newest frame, however many came
    assert last.seq == worker.frames_published - 1
    assert last.image.shape == (48, 64, 3) and not last.image.flags.writeable
    assert last.source == "images in shots (4)"
    assert not worker.running
    qtbot.wait(20)  # deliver the notifications still queued
    assert notified == sorted(set(notified)) and notified[-1] == last.seq


def test_seq_and_timestamps_increase(qtbot, capture, image_folder):
    _, worker = capture(ImageFolderSource(image_folder, fps=50.0))
    seen = []
    worker.frame_ready.connect(lambda s: seen.append((s, worker.latest())))
    qtbot.waitUntil(lambda: len(seen) >= 6, timeout=3000)
    seqs = [s for s, _ in seen]
    assert seqs == sorted(set(seqs))
    frames = [f for _, f in seen]
    assert all(b.timestamp >= a.timestamp for a, b in zip(frames, frames[1:], strict=False))


def test_lost_source_is_reopened_and_reported(qtbot, capture):
    src = FlakySource(frames_per_open=3)
    _, worker = capture(src, reopen_max_s=0.4)
    errors = []
    worker.errored.connect(errors.append)
    qtbot.waitUntil(lambda: src.opens >= 3, timeout=5000)
    qtbot.waitUntil(lambda: len(errors) >= 2, timeout=2000)
    assert "flaky test source: no frame" in errors[0] and "re-opening in 0.2 s" in errors[0]
    assert worker.reopen_count >= 2
    assert src.closes >= 2  # closed before each re-open


def test_open_failures_back_off_then_recover(qtbot, capture):
    src = FlakySource(frames_per_open=1000, open_failures=2)
    _, worker = capture(src)
    errors = []
    worker.errored.connect(errors.append)
    with qtbot.waitSignal(worker.opened, timeout=5000):
        pass
    assert errors[:2] == [
        "flaky test source did not open: simulated unplugged cable; trying again in 0.2 s",
        "flaky test source did not open: simulated unplugged cable; trying again in 0.4 s"]
    qtbot.waitUntil(lambda: worker.latest() is not None, timeout=2000)


def test_exception_in_read_is_reported_not_raised(qtbot, capture):
    src = FlakySource(frames_per_open=1000, raise_on=4)
    _, worker = capture(src)
    with qtbot.waitSignal(worker.errored, timeout=3000) as err:
        pass
    assert "RuntimeError: driver hiccup" in err.args[0]
    qtbot.waitUntil(lambda: src.opens >= 2 and worker.frames_published >= 5, timeout=3000)


def test_max_fps_limits_the_published_rate_not_reads(qtbot, capture):
    src = FlakySource(frames_per_open=10**9, gap_s=0.001)
    _, worker = capture(src, max_fps=20.0)
    seen = {}

    def note(_seq):
        f = worker.latest()
        seen[f.seq] = f.timestamp

    worker.frame_ready.connect(note)
    qtbot.waitUntil(lambda: len(seen) >= 16, timeout=10000)
    # a source ~50x faster than the cap: on average no more than max_fps, plus the
    # bucket's burst, however fast the source reads
    first, last = min(seen), max(seen)
    span = seen[last] - seen[first]
    assert (last - first) <= 20.0 * span + CaptureWorker.BURST_FRAMES
    assert worker.frames_read > 5 * worker.frames_published


class JitterySource(FlakySource):
    """25 frames per second on average, delivered in late pairs (gaps of 10 and 70 ms),
    as a network stream does when the machine is busy."""

    def __init__(self, n):
        super().__init__(frames_per_open=n)
        self.gaps = [0.010, 0.070] * n

    def read(self):
        self.gap_s = self.gaps[self.reads]
        return super().read()


def test_max_fps_above_the_camera_rate_drops_no_jittery_frame(qtbot, capture):
    # cap 30 fps, camera 25 fps: a cap that spaced frames 1/30 s apart dropped every
    # early frame of a pair (the console's pane ran at 21 fps that way)
    src = JitterySource(30)
    _, worker = capture(src, max_fps=30.0)
    qtbot.waitUntil(lambda: src.reads >= 30, timeout=10000)
    qtbot.waitUntil(lambda: worker.frames_read == 30, timeout=3000)
    assert worker.frames_published == worker.frames_read == 30


def test_fps_is_measured(qtbot, image_folder):
    src = ImageFolderSource(image_folder, fps=40.0)
    worker = CaptureWorker(src, fps_window_s=0.25)
    thread = QtCore.QThread()
    worker.moveToThread(thread)
    thread.started.connect(worker.run)
    worker.finished.connect(thread.quit)
    rates = []
    worker.fps_measured.connect(rates.append)
    thread.start()
    try:
        qtbot.waitUntil(lambda: len(rates) >= 2, timeout=3000)
    finally:
        assert stop_capture(thread, worker)
    # a paced 40 fps source can be slower (busy machine), never faster
    assert all(0 < r <= 40.0 * 1.15 for r in rates), rates


def test_stop_during_back_off_and_before_start(qtbot):
    src = FlakySource(open_failures=10**6)
    thread, worker = start_capture(src, reopen_max_s=5.0)
    with qtbot.waitSignal(worker.errored, timeout=3000):
        pass
    qtbot.wait(300)  # well inside a back-off wait
    t0 = time.monotonic()
    assert stop_capture(thread, worker)
    print(f"stop during back-off took {1000 * (time.monotonic() - t0):.1f} ms")
    # stopped before the event loop ever started it: the thread never runs
    thread2, worker2 = start_capture(FlakySource())
    assert stop_capture(thread2, worker2)
    qtbot.wait(50)
    assert not thread2.isRunning() and worker2.frames_read == 0


def test_bad_spec_raises_at_once():
    with pytest.raises(CameraError, match="nowhere"):
        start_capture("/nowhere/at/all")


def test_signals_reach_plain_callables_in_the_thread_that_made_the_worker(qtbot, capture,
                                                                          image_folder):
    # PySide6 runs a lambda in the emitting thread; the worker must emit in this one
    here = threading.get_ident()
    where = []
    _, worker = capture(ImageFolderSource(image_folder, fps=50.0))
    worker.opened.connect(lambda d: where.append(("opened", threading.get_ident())))
    worker.frame_ready.connect(lambda s: where.append(("frame", threading.get_ident())))
    qtbot.waitUntil(lambda: len(where) >= 4, timeout=3000)
    assert where[0][0] == "opened"
    assert {ident for _, ident in where} == {here}


def test_stop_while_ffmpeg_waits_on_a_silent_server(qtbot):
    import socket

    from services.camera.sources import StreamSource

    with socket.socket() as silent:  # listens (the kernel accepts), never says a word
        silent.bind(("127.0.0.1", 0))
        silent.listen(4)
        url = f"http://127.0.0.1:{silent.getsockname()[1]}/stream.mjpg"
        thread, worker = start_capture(StreamSource(url, open_timeout_s=0.5))
        errors = []
        worker.errored.connect(errors.append)
        try:
            qtbot.waitUntil(lambda: bool(errors), timeout=5000)
            assert f"stream {url} did not open: no answer within 0.5 s" in errors[0]
            qtbot.wait(300)  # 0.2 s back-off, then the second open blocks for 0.5 s
        finally:
            t0 = time.monotonic()
            assert stop_capture(thread, worker)  # the blocked open ends at its timeout
            print(f"\nstop with FFmpeg blocked in open took {1000 * (time.monotonic() - t0):.0f} ms")
