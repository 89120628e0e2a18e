"""RTDE state rate the console receives from a (simulated) UR controller.

Usage::

    python benchmarks/ur_state_rate.py [--seconds 10] [--hz 125 500] [--seed 7]

Starts ``gripsight sim --robot ur`` and a Console on it (offscreen Qt unless
QT_QPA_PLATFORM is set), exactly as ``gripsight`` wires it with ``robot.kind = "ur"``:
camera pane, capture, vision worker, the UR controller panel. For each asked rate
(``robot.ur_rtde_hz``) it counts, once a second for ``--seconds``, the RTDE packages the
link received in the last second, while the arm jogs back and forth (±40 mm at
150 mm/s), and prints the median and the lowest count with the console process's CPU
time per wall second. A script: it prints figures, it asserts nothing.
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--hz", type=float, nargs="+", default=[125.0, 500.0])
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args(argv)

    os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    os.environ["GRIPSIGHT_DATA_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    os.environ["GRIPSIGHT_CONFIG_DIR"] = tempfile.mkdtemp(prefix="gripsight-bench-")
    from PySide6 import QtCore, QtWidgets

    from app.composition import Console, resolve_endpoints
    from services.geometry import Pose
    from services.settings import Settings, with_value
    from services.sim.process import SimProcess

    qapp = QtWidgets.QApplication.instance() or QtWidgets.QApplication([])

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            qapp.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 20)

    sim = SimProcess.start(seed=args.seed, robot="ur", timeout_s=60.0)
    try:
        print(f"{'asked Hz':>8} {'median Hz':>10} {'lowest Hz':>10} {'console CPU s/s':>16} "
              f"{'load avg':>9}")
        for hz in args.hz:
            s = with_value(with_value(Settings(), "robot.kind", "ur"), "robot.ur_rtde_hz", hz)
            console = Console(s, resolve_endpoints(s, sim), sim=sim)
            console.window.show()
            console.start()
            try:
                end = time.monotonic() + 20.0
                while console.robot.state != "connected" and time.monotonic() < end:
                    spin(0.1)
                spin(1.5)
                counts, sign, cmd = [], 1.0, None
                cpu0, t0 = time.process_time(), time.monotonic()
                for _ in range(int(args.seconds)):
                    if cmd is None or cmd.finished:
                        cmd = console.robot.move_linear(
                            Pose(450.0, 40.0 * sign, 400.0, 180.0, 0, 0), 150.0)
                        sign = -sign
                    spin(1.0)
                    counts.append(console.robot.state_rate_hz)
                cpu = (time.process_time() - cpu0) / (time.monotonic() - t0)
                print(f"{hz:8.0f} {statistics.median(counts):10.0f} {min(counts):10.0f} "
                      f"{cpu:16.2f} {os.getloadavg()[0]:9.1f}")
            finally:
                console.shutdown()
                console.window.close()
                spin(0.5)
    finally:
        sim.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
