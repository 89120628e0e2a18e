"""Status reads a second over the Robotiq link, on the simulated 2F-85's pseudo-terminal.

Usage::

    python benchmarks/robotiq_status.py [--seconds 5] [--poll-hz 10]

Starts the real simulator process (``--gripper robotiq``) and a
:class:`~services.gripper.robotiq.link.RobotiqGripperLink` on it (activation included),
then measures, each over ``--seconds``:

* ``back to back``: a new status read (function 4, 3 registers) as soon as the last
  one is answered, one in flight at a time (Modbus allows no more): the most the link
  and the slave sustain, and the round trip;
* ``polling``: the link's own status polling at ``--poll-hz`` (the console's rate),
  the statuses received a second and the wire load it puts on a 115200-baud bus
  (8 bytes out, 11 back, 10 bits a byte on the wire);
* ``close``: the statuses a second the link reads while the fingers close
  (``WATCH_INTERVAL_MS``);
* ``hang-up``: the port closed for 0.5 s (sim ``gripper_hang_up``) during a close:
  how long until the close fails "gripper link lost", and until the link is connected
  (re-activated) again.

A script: it prints figures (wall and CPU time, and the load average beside them), it
asserts nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--poll-hz", type=float, default=10.0)
    args = ap.parse_args()

    from PySide6 import QtCore

    from services.gripper.robotiq.link import RobotiqGripperLink
    from services.settings import GripperSettings
    from services.sim.process import SimProcess

    _app = QtCore.QCoreApplication.instance() or QtCore.QCoreApplication(sys.argv[:1])

    def spin(pred, limit):
        """Run the event loop (idle when nothing happens, so CPU time is the link's)
        until ``pred()`` or ``limit`` seconds."""
        loop, end = QtCore.QEventLoop(), time.monotonic() + limit
        check = QtCore.QTimer(interval=5)
        check.timeout.connect(lambda: (pred() or time.monotonic() > end) and loop.quit())
        check.start()
        if not pred():
            loop.exec()
        check.stop()
        return pred()

    with SimProcess.start(seed=7, gripper="robotiq") as sim:
        link = RobotiqGripperLink(dataclasses.replace(GripperSettings(), kind="robotiq-2f"),
                                  poll_status_hz=None)
        t0 = time.monotonic()
        link.open_port(sim.gripper_port)
        if not spin(lambda: link.state == "connected", 20.0):
            print(f"the link did not connect: {link.retry_reason}", file=sys.stderr)
            return 1
        print(f"activated and connected in {time.monotonic() - t0:.2f} s")

        # back to back
        rtts: list[float] = []

        def again(_st=None, t_sent=[0.0]):  # noqa: B006 (one cell, on purpose)
            now = time.monotonic()
            if t_sent[0]:
                rtts.append(now - t_sent[0])
            t_sent[0] = now
            if now - start < args.seconds:
                link.query_status().done.connect(again)
        start, cpu0 = time.monotonic(), time.process_time()
        again()
        spin(lambda: time.monotonic() - start > args.seconds + 0.5, args.seconds + 1.0)
        wall, cpu = time.monotonic() - start, time.process_time() - cpu0
        print(f"back to back: {len(rtts) / args.seconds:.0f} status reads/s, round trip "
              f"median {1000 * statistics.median(rtts):.1f} ms, p95 "
              f"{1000 * sorted(rtts)[int(0.95 * len(rtts))]:.1f} ms "
              f"(wall {wall:.1f} s, CPU {cpu:.1f} s)")

        # the link's polling
        got = []
        link.status_received.connect(lambda st: got.append(time.monotonic()))
        link.set_status_polling(args.poll_hz)
        start, cpu0 = time.monotonic(), time.process_time()
        spin(lambda: False, args.seconds)
        link.set_status_polling(None)
        rate = len(got) / args.seconds
        print(f"polling at {args.poll_hz:g} Hz: {rate:.1f} statuses/s received, bus load "
              f"{100 * rate * 19 * 10 / 115200:.1f} % of 115200 baud "
              f"(CPU {time.process_time() - cpu0:.2f} s in {args.seconds:g} s)")

        # during a close
        got.clear()
        sim.control("teleport", pose=[450.0, 0.0, 300.0, 180.0, 0.0, 0.0])
        close = link.close_fingers(20.0)
        t_close = time.monotonic()
        spin(lambda: close.finished, 10.0)
        dt = time.monotonic() - t_close
        print(f"close on nothing: {close.state} in {dt:.2f} s, {len(got) / dt:.0f} statuses/s "
              "read while the fingers moved")
        # the port closed mid-close
        opened = link.open_fingers()
        spin(lambda: opened.finished, 10.0)
        close = link.close_fingers(235.0)
        spin(lambda: close.state == "accepted" or close.finished, 5.0)
        t_hang = time.monotonic()
        sim.control("gripper_hang_up", seconds=0.5)
        spin(lambda: close.finished, 10.0)
        t_lost = time.monotonic()
        spin(lambda: link.state == "connected", 20.0)
        print(f"hang-up mid-close: close {close.state} ({close.reason}) "
              f"{1000 * (t_lost - t_hang):.0f} ms after the hang-up request; connected and "
              f"re-activated {time.monotonic() - t_hang:.2f} s after it")
        link.close()
        spin(lambda: False, 0.1)
    print(f"load average {' '.join(f'{v:.1f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
