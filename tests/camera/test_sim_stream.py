"""The capture worker on the simulated cell's MJPEG stream (the hardware code path)."""

from __future__ import annotations

import time

from services.camera.sources import StreamSource, source_for
from services.camera.worker import start_capture, stop_capture


def test_stream_frames_from_the_sim_then_loss_is_reported(qtbot, sim_cell):
    assert isinstance(source_for(sim_cell.camera_url), StreamSource)
    thread, worker = start_capture(sim_cell.camera_url)
    try:
        errors, rates = [], []
        worker.errored.connect(errors.append)
        worker.fps_measured.connect(rates.append)
        with qtbot.waitSignal(worker.opened, timeout=10000) as opened:
            pass
        assert opened.args == [sim_cell.camera_url]
        qtbot.waitUntil(lambda: worker.frames_published >= 10, timeout=10000)
        t0, n0 = time.monotonic(), worker.frames_published
        qtbot.waitUntil(lambda: len(rates) >= 2, timeout=10000)
        n1, t1 = worker.frames_published, time.monotonic()
        frame = worker.latest()
        assert frame.image.shape == (480, 640, 3) and frame.source == sim_cell.camera_url
        assert 0 < frame.image.mean() < 255  # a rendered table, not a blank
        print(f"\nsim stream: {(n1 - n0) / (t1 - t0):.1f} frames/s over {t1 - t0:.2f} s; "
              f"fps_measured {[round(r, 1) for r in rates]}")
        assert errors == []

        sim_cell.stop()  # the stream goes away
        t_stop = time.monotonic()
        qtbot.waitUntil(lambda: any("no frame" in e for e in errors), timeout=10000)
        print(f"stream loss reported {1000 * (time.monotonic() - t_stop):.0f} ms after the "
              f"cell stopped: {errors[0]!r}")
        assert sim_cell.camera_url in errors[0] and "re-opening in" in errors[0]
    finally:
        t = time.monotonic()
        assert stop_capture(thread, worker)
        print(f"stop_capture took {1000 * (time.monotonic() - t):.0f} ms")
