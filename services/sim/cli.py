"""``gripsight sim``: run the simulated cell as its own process.

With ``--ready-json`` the process prints exactly one JSON line on stdout once every
server listens::

    {"robot": ["127.0.0.1", 40123], "camera": "http://127.0.0.1:40124/stream.mjpg",
     "gripper": "/dev/pts/5", "control": ["127.0.0.1", 40125],
     "kinds": {"robot": "line", "gripper": "sentence"}}

``--robot`` and ``--gripper`` choose the simulated controller of each device kind; the
robot entry is ``[host, port]`` for the line protocol and an object with the kind's
ports for the others (e.g. ``{"kind": "ur", "host": ..., "rtde": 30004, ...}``).

and logs only to stderr. SIGTERM or SIGINT shut it down cleanly.
"""

from __future__ import annotations

import argparse
import ipaddress
import json
import logging
import os
import signal
import socket
import sys
import threading
import time

__all__ = ["add_arguments", "run"]


def _port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a port is an integer 0..65535, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"a port is an integer 0..65535, got {v}")
    return v


def _fps(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"fps is a number 1..60, got {text!r}") from None
    if not 1.0 <= v <= 60.0:
        raise argparse.ArgumentTypeError(f"fps is a number 1..60, got {v}")
    return v


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``gripsight sim``."""
    parser.add_argument("--seed", type=int, default=1, help="scene seed (default 1)")
    parser.add_argument("--fps", type=_fps, default=25.0, help="camera frame rate, Hz (default 25)")
    parser.add_argument("--n-distractors", type=int, default=3,
                        help="objects besides the two clips (0..6, default 3)")
    parser.add_argument("--robot", choices=("line", "ur"), default="line",
                        help="simulated robot controller: 'line' (Gripsight's line protocol) or "
                             "'ur' (a Universal Robots controller); default line")
    parser.add_argument("--gripper", choices=("sentence", "robotiq"), default="sentence",
                        help="simulated gripper: 'sentence' (Gripsight's sentence protocol) or "
                             "'robotiq' (a Robotiq 2F over Modbus RTU); default sentence")
    parser.add_argument("--robot-port", type=_port, default=0, help="robot TCP port (0 = any free)")
    parser.add_argument("--camera-port", type=_port, default=0, help="camera HTTP port (0 = any free)")
    parser.add_argument("--control-port", type=_port, default=0,
                        help="control/ground-truth port (0 = any free)")
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (default 127.0.0.1)")
    parser.add_argument("--allow-remote", action="store_true",
                        help="allow a non-loopback --host (the cell has no authentication)")
    parser.add_argument("--ready-json", action="store_true",
                        help="print one JSON line with the endpoints on stdout when ready")
    parser.add_argument("--exit-with-parent", action="store_true",
                        help="shut down when the parent process goes away (used by SimProcess)")
    parser.add_argument("--exposure", type=float, default=1.0,
                        help="camera exposure gain (default 1; 0.1..4)")
    parser.add_argument("--white-balance", type=float, default=None, metavar="K",
                        help="camera white-balance setting, K (default: balanced for the light)")
    parser.add_argument("--light-colour", type=float, default=5500.0, metavar="K",
                        help="colour temperature of the light, K (default 5500, neutral)")
    parser.add_argument("--wb-gains", type=float, nargs=3, default=None, metavar=("B", "G", "R"),
                        help="explicit white-balance channel gains (override --white-balance)")
    parser.add_argument("--awb-drift", type=float, default=0.0, metavar="FRACTION",
                        help="auto white balance drifting by up to this fraction (e.g. 0.06)")
    parser.add_argument("--plain-blocks", action="store_true",
                        help="put the texture-poor plain blocks in every scene")
    parser.add_argument("--log-level", default="INFO",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"], help="stderr log level")


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def _describe_robot(entry) -> str:
    if isinstance(entry, dict):
        ports = ", ".join(f"{k} {v}" for k, v in entry.items() if k not in ("kind", "host"))
        return f"{entry.get('kind')} at {entry.get('host')} ({ports})"
    return f"line protocol, tcp {entry[0]}:{entry[1]}"


def run(args: argparse.Namespace) -> int:
    """Run the cell until SIGTERM/SIGINT; returns the exit code."""
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("gripsight.sim")
    if not args.allow_remote and not _is_loopback(args.host):
        print(f"gripsight sim: refusing to bind {args.host!r}: not a loopback address "
              "(pass --allow-remote to expose the unauthenticated cell)", file=sys.stderr)
        return 2
    from services import thread_policy
    from services.sim.cell import Cell  # heavy imports after argument checks
    from services.sim.light import Light, LightError

    thread_policy.apply("sim")  # the renderer shares the two cores with the console

    try:
        light = Light(exposure=args.exposure, light_k=args.light_colour,
                      white_balance_k=args.white_balance,
                      gains=None if args.wb_gains is None else tuple(args.wb_gains),
                      awb_drift=args.awb_drift)
    except LightError as exc:
        print(f"gripsight sim: {exc}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        cell = Cell(args.seed, fps=args.fps, host=args.host, robot_port=args.robot_port,
                    camera_port=args.camera_port, control_port=args.control_port,
                    n_distractors=args.n_distractors, robot_kind=args.robot,
                    gripper_kind=args.gripper, light=light, plain_blocks=args.plain_blocks)
    except (OSError, ValueError) as exc:
        print(f"gripsight sim: cannot start the cell: {exc}", file=sys.stderr)
        return 1
    stop = threading.Event()

    def _on_signal(signum, _frame):
        log.info("signal %d: shutting down", signum)
        stop.set()

    signal.signal(signal.SIGTERM, _on_signal)
    signal.signal(signal.SIGINT, _on_signal)
    try:
        cell.start()
        ep = cell.endpoints()
        log.info("cell ready in %.2f s", time.monotonic() - t0)
        if args.ready_json:
            sys.stdout.write(json.dumps(ep) + "\n")
            sys.stdout.flush()
        else:
            print(f"Gripsight simulated cell (seed {args.seed}) ready:\n"
                  f"  robot controller  {_describe_robot(ep['robot'])}\n"
                  f"  camera stream     {ep['camera']}\n"
                  f"  gripper serial    {ep['gripper']} (115200 8N1, {args.gripper})\n"
                  f"  control port      tcp {ep['control'][0]}:{ep['control'][1]} (JSON lines)\n"
                  "Ctrl-C to stop.", flush=True)
        parent = os.getppid()
        while not stop.wait(0.5):
            if args.exit_with_parent and os.getppid() != parent:
                log.warning("parent process %d is gone: shutting down", parent)
                break
    finally:
        cell.stop()
        log.info("cell stopped")
    return 0
