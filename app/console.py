"""``gripsight`` / ``gripsight console`` and ``gripsight screenshot``.

Starts the simulated cell when the settings leave any device to it, then the console.
On a machine without a display it says so in one line and names the alternatives.
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run", "add_screenshot_arguments", "run_screenshot",
           "display_problem"]

HEADLESS_HINT = ("run it under a virtual display (xvfb-run -a gripsight), or use the headless "
                 "commands: gripsight identify | accuracy | pick --sim (see gripsight --help)")
XCB_PACKAGES = ("xvfb libxcb-cursor0 libxkbcommon-x11-0 libxcb-icccm4 libxcb-keysyms1 "
                "libxcb-randr0 libxcb-render-util0 libxcb-shape0 libxcb-xinerama0 libegl1 libgl1")


def display_problem(env: dict | None = None, platform: str | None = None) -> str | None:
    """Why Qt could not open a window here, in one line; None when it can."""
    env = os.environ if env is None else env
    platform = sys.platform if platform is None else platform
    qpa = env.get("QT_QPA_PLATFORM", "")
    if qpa.startswith(("offscreen", "minimal", "vnc")) or not platform.startswith("linux"):
        return None
    if qpa.startswith("wayland") and env.get("WAYLAND_DISPLAY"):
        return None
    if not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY"):
        return f"gripsight: no display found (DISPLAY is not set); {HEADLESS_HINT}"
    if env.get("DISPLAY") and ctypes.util.find_library("xcb-cursor") is None:
        # Qt 6's xcb plugin aborts without libxcb-cursor0; say so instead of a core dump.
        return ("gripsight: Qt's X11 plugin needs libxcb-cursor0 and friends; install them with "
                f"'sudo apt-get install {XCB_PACKAGES}'")
    return None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--camera", metavar="SPEC",
                   help="camera source: 'sim', a webcam index, a stream URL, a video file or an "
                        "image folder (overrides the settings)")
    p.add_argument("--robot", metavar="KIND|HOST:PORT",
                   help="robot controller kind ('line' or 'ur') or address (override the "
                        "settings; a kind alone runs that kind on the simulated cell)")
    p.add_argument("--gripper", metavar="KIND|DEVICE",
                   help="gripper kind ('sentence' or 'robotiq-2f') or serial device (override "
                        "the settings; a kind alone runs that kind on the simulated cell)")
    p.add_argument("--seed", type=int, help="seed of the simulated scene")
    p.add_argument("--settings", metavar="FILE", type=Path,
                   help="settings file (default: the user's config directory)")


def add_screenshot_arguments(p: argparse.ArgumentParser) -> None:
    add_arguments(p)
    p.add_argument("--out", type=Path, default=Path("console.png"), help="PNG to write")
    p.add_argument("--frames", type=int, default=20, help="frames to receive before the grab")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds to wait for them")
    p.add_argument("--width", type=int, default=0, metavar="PX",
                   help="scale the picture to this width (0: the window's own)")
    p.add_argument("--palette", action="store_true",
                   help="write 256 colours (a smaller PNG, e.g. for the README)")


def _settings_from_args(args) -> tuple:
    from services.settings import GRIPPER_KINDS, ROBOT_KINDS, load_settings, with_value

    settings, problems = load_settings(args.settings)
    if args.camera:
        settings = with_value(settings, "camera.source", args.camera)
    if args.robot in ROBOT_KINDS:
        settings = with_value(settings, "robot.kind", args.robot)
    elif args.robot:
        host, _, port = args.robot.rpartition(":")
        if not host or not port.isdigit():
            raise SystemExit(f"gripsight: --robot expects HOST:PORT, got {args.robot!r}")
        settings = with_value(with_value(settings, "robot.host", host), "robot.port", int(port))
    if args.gripper in GRIPPER_KINDS:
        settings = with_value(settings, "gripper.kind", args.gripper)
    elif args.gripper:
        settings = with_value(settings, "gripper.port", args.gripper)
    if args.seed is not None:
        settings = with_value(settings, "sim.seed", args.seed)
    return settings, problems


def build(args, app):
    """Start what the settings ask for; returns (console, sim or None)."""
    from app.composition import Console, needs_sim, resolve_endpoints, start_sim

    settings, problems = _settings_from_args(args)
    sim = None
    if needs_sim(settings):
        t0 = time.monotonic()
        sim = start_sim(settings)
        problems = [*problems]
        startup = time.monotonic() - t0
    try:
        console = Console(settings, resolve_endpoints(settings, sim), sim=sim,
                          settings_problems=problems)
    except BaseException:
        if sim is not None:
            sim.stop()
        raise
    if sim is not None:
        console.log_pane.append("info", f"simulated cell started in {startup:.2f} s")
    return console, sim


def _run(args, *, screenshot: bool) -> int:
    problem = display_problem()
    if problem and not screenshot:
        print(problem, file=sys.stderr)
        return 2
    if problem and screenshot:
        os.environ["QT_QPA_PLATFORM"] = "offscreen"
    from PySide6 import QtCore, QtGui, QtWidgets

    t_start = time.monotonic()
    app = QtWidgets.QApplication.instance() or QtWidgets.QApplication(sys.argv[:1])
    app.setApplicationName("Gripsight")
    from widgets.icons import app_icon

    app.setWindowIcon(app_icon())
    app.setDesktopFileName("gripsight")  # assets/gripsight.desktop, as installed
    try:
        console, sim = build(args, app)
    except Exception as exc:
        print(f"gripsight: could not start: {exc}", file=sys.stderr)
        return 1
    try:
        console.window.show()
        console.start()
        if not screenshot:
            shown = [False]

            def first_frame() -> None:
                if console.frames_received and not shown[0]:
                    shown[0] = True
                    console.log_pane.append(
                        "info", f"first frame {time.monotonic() - t_start:.2f} s after start")
            t = QtCore.QTimer(console)
            t.timeout.connect(first_frame)
            t.start(50)
            return app.exec()
        deadline = time.monotonic() + args.timeout
        while console.frames_received < args.frames and time.monotonic() < deadline:
            app.processEvents(QtCore.QEventLoop.ProcessEventsFlag.AllEvents, 50)
            time.sleep(0.01)
        for _ in range(20):
            app.processEvents()
            time.sleep(0.02)
        if console.frames_received < args.frames:
            print(f"gripsight: only {console.frames_received} frames in {args.timeout:.0f} s",
                  file=sys.stderr)
        pix = console.window.grab().toImage()
        if args.width > 0:
            pix = pix.scaledToWidth(args.width, QtCore.Qt.TransformationMode.SmoothTransformation)
        if args.palette:
            pix = pix.convertToFormat(QtGui.QImage.Format.Format_Indexed8,
                                      QtCore.Qt.ImageConversionFlag.AvoidDither)
        ok = pix.save(str(args.out), "PNG", 9)
        print(f"{'wrote' if ok else 'could not write'} {args.out} "
              f"({pix.width()}x{pix.height()}, {console.frames_received} frames, "
              f"start to grab {time.monotonic() - t_start:.1f} s)")
        return 0 if ok else 1
    finally:
        console.shutdown()
        console.window.close()
        if sim is not None:
            sim.stop()


def run(args) -> int:
    return _run(args, screenshot=False)


def run_screenshot(args) -> int:
    return _run(args, screenshot=True)
