"""Frame rate of the console's camera pane on the simulated cell, with vision idle and
with vision identifying a taught object.

Usage::

    python benchmarks/console_rate.py [--seconds 8] [--max-fps 30] [--seed 7]

Starts the real simulator process and a Console on it (offscreen Qt unless
QT_QPA_PLATFORM is set), exactly as ``gripsight`` wires it. Then, for each phase, it
counts over ``--seconds``: the frames the sim rendered, the frames the capture worker
read and published, the frames the pane showed, and the identification results the
console received, with their median wall time (frame sent to the identification
process and result back, as the console's status bar shows it).

Phases: ``empty library`` (nothing taught), then ``1 model`` (the yellow clip, taught
from a frame at the home pose with its top face boxed, then turned 30 degrees so that
identification has work to do).

A script: it prints figures, it asserts nothing. The issue's target is that the pane
keeps the camera's rate (the sim's camera runs at 25 fps) while vision runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# The yellow clip at (470, 50) on the table, yaw 0, seen from the home pose of the
# sim's default camera: its top face lies inside this box (x, y, w, h in pixels).
_CLIP_XY = (470.0, 50.0)
_CLIP_ROI = (287, 145, 138, 65)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each phase")
    ap.add_argument("--max-fps", type=float, default=30.0, help="camera.max_fps setting")
    ap.add_argument("--seed", type=int, default=7, help="sim world seed")
    args = ap.parse_args(argv)

    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    os.environ["GRIPSIGHT_DATA_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    os.environ["GRIPSIGHT_CONFIG_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    from PySide6 import QtCore, QtWidgets

    from app.composition import Console, resolve_endpoints
    from services.settings import Settings, with_value
    from services.sim.process import SimProcess
    from services.vision.models import teach

    qapp = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            qapp.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)

    sim = SimProcess.start(seed=args.seed)
    console = None
    try:
        settings = with_value(Settings(), "camera.max_fps", args.max_fps)
        console = Console(settings, resolve_endpoints(settings, sim), sim=sim)
        console.window.show()
        console.start()
        spin(3.0)
        if console.latest() is None:
            print("console_rate: no frame from the simulated camera in 3 s", file=sys.stderr)
            return 1
        print(f"sim seed {args.seed}, camera.max_fps {args.max_fps:g}, phases of "
              f"{args.seconds:g} s, {os.cpu_count()} cores")
        print(f"{'phase':<15} {'sim fps':>8} {'read fps':>9} {'published':>10} "
              f"{'pane fps':>9} {'vision Hz':>10} {'vision ms':>10} {'load avg':>9}")
        elapsed: list[float] = []  # appended from the vision thread
        console.vision.worker.identified.connect(lambda r: elapsed.append(r.elapsed_ms))

        def phase(name: str) -> None:
            worker = console._capture[1]
            vis = console.vision
            s0 = sim.control("stats")["camera"]["frames_rendered"]
            r0, p0 = worker.frames_read, worker.frames_published
            f0, v0 = console.pane.frames_shown, vis.results_received
            elapsed.clear()
            t0 = time.monotonic()
            spin(args.seconds)
            dt = time.monotonic() - t0
            s1 = sim.control("stats")["camera"]["frames_rendered"]
            print(f"{name:<15} {(s1 - s0) / dt:8.1f} {(worker.frames_read - r0) / dt:9.1f} "
                  f"{(worker.frames_published - p0) / dt:10.1f} "
                  f"{(console.pane.frames_shown - f0) / dt:9.1f} "
                  f"{(vis.results_received - v0) / dt:10.1f} "
                  f"{statistics.median(elapsed) if elapsed else float('nan'):10.1f} "
                  f"{os.getloadavg()[0]:9.2f}")

        phase("empty library")
        sim.control("place", name="yellow_clip", x=_CLIP_XY[0], y=_CLIP_XY[1], yaw_deg=0.0)
        spin(1.0)
        model = teach(console.latest().image, _CLIP_ROI, name="yellow clip",
                      detector=console.vision.detector)
        console.vision.library.add(model)
        console.vision.library_widget.reload()
        sim.control("place", name="yellow_clip", x=_CLIP_XY[0], y=_CLIP_XY[1], yaw_deg=30.0)
        spin(1.0)
        phase("1 model")
        last = console.vision.latest_result
        if last is not None:
            print("last identification: "
                  + "; ".join(d.detail for d in last.identification.detections))
        return 0
    finally:
        if console is not None:
            console.shutdown()
        sim.stop()


if __name__ == "__main__":
    raise SystemExit(main())
