"""``gripsight serve [--sim] [--endpoint opc.tcp://HOST:PORT]``: the cell without windows,
driven by a line controller over OPC UA.

    [settings] --> links, capture, vision, PickSequence (app.cell_wiring)
        --> CellControl (services.cell.control) --> CellServer (asyncua, own thread)
    [line controller] --OPC UA--> Identify / Measure / Pick / Stop / Reset

Prints one JSON line on stdout when it serves (``endpoint``, ``state``, ``security``,
and with ``--sim`` the simulated cell's endpoints); logs to stderr; every cycle goes to
the run log. SIGTERM or SIGINT stops the running cycle (the robot with it), closes the
sessions and exits 0. There is no operator here, so remote control is always on: the
line controller's Stop, or SIGTERM, is the stop.
"""

from __future__ import annotations

import argparse
import getpass
import json
import logging
import os
import signal
import sys
import time
from pathlib import Path

__all__ = ["add_arguments", "run"]

log = logging.getLogger("gripsight.serve")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sim", action="store_true", help="serve the simulated cell (started here)")
    p.add_argument("--endpoint", default=None,
                   help="opc.tcp://HOST:PORT to listen on (default: settings opcua.endpoint, "
                        "opc.tcp://127.0.0.1:4840; port 0 = any free port)")
    p.add_argument("--security", default=None,
                   choices=("none", "Basic256Sha256", "Aes256Sha256RsaPss", "Aes128Sha256RsaOaep"),
                   help="SignAndEncrypt policy (default: settings opcua.security)")
    p.add_argument("--seed", type=int, default=None,
                   help="scene seed of the simulated cell (default: settings sim.seed)")
    p.add_argument("--settings", type=Path, default=None,
                   help="settings file (default: the user's config directory)")
    p.add_argument("--add-user", metavar="NAME", default=None,
                   help="set NAME's password (read from stdin, or asked for on a terminal), "
                        "store its hash and exit")
    p.add_argument("--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def _add_user(name: str) -> int:
    from services.cell.security import ServerConfigError, UserStore
    from services.paths import data_dir

    if sys.stdin.isatty():
        password = getpass.getpass(f"password for {name}: ")
        if getpass.getpass("again: ") != password:
            print("gripsight serve: the passwords differ", file=sys.stderr)
            return 2
    else:
        password = sys.stdin.readline().rstrip("\n")
    store = UserStore(data_dir() / "opcua" / "users.json")
    try:
        store.set_password(name, password)
    except ServerConfigError as exc:
        print(f"gripsight serve: {exc}", file=sys.stderr)
        return 2
    print(f"user {name!r} stored in {store.path} (scrypt hash)")
    return 0


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=getattr(logging, args.log_level), stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    for noisy in ("asyncua", "asyncua.server", "asyncua.common"):
        logging.getLogger(noisy).setLevel(logging.ERROR)
    if args.add_user:
        return _add_user(args.add_user)
    from services.cell.security import ServerConfigError, UserStore, check_endpoint
    from services.paths import data_dir
    from services.settings import load_settings, with_value

    settings, problems = load_settings(args.settings)
    for p in problems:
        log.warning("settings: %s", p)
    if args.endpoint:
        settings = with_value(settings, "opcua.endpoint", args.endpoint)
    if args.security:
        settings = with_value(settings, "opcua.security", args.security)
    o = settings.opcua
    try:  # refuse an unprotected endpoint before anything starts
        check_endpoint(o.endpoint, o.security, UserStore(data_dir() / "opcua" / "users.json"))
    except ServerConfigError as exc:
        print(f"gripsight serve: {exc}", file=sys.stderr)
        return 2
    return _serve(settings, sim=args.sim, seed=args.seed)


def _serve(settings, *, sim: bool, seed) -> int:
    from PySide6 import QtCore

    from app.cell_wiring import build_cell
    from services.cell.control import CellControl
    from services.cell.opcua_server import CellServer, ServerConfigError
    from services.endpoints import resolve_endpoints
    from services.paths import data_dir, library_dir
    from services.pick.calibration_choice import ensure_calibration
    from services.run_log import RunLog, RunLogError
    from services.sim.process import start_sim
    from services.vision.models import ModelLibrary

    def say(level: str, msg: str) -> None:
        log.log(getattr(logging, level.upper(), logging.INFO), msg)

    app = QtCore.QCoreApplication.instance() or QtCore.QCoreApplication(sys.argv[:1])
    try:
        calibration = ensure_calibration(settings, simulated=sim, log=say)
    except Exception as exc:  # the cell serves, but refuses motion until calibrated
        calibration = None
        log.warning("no calibration (%s): Measure and Pick are refused until one is loaded", exc)
    models, problems = ModelLibrary(library_dir(settings.vision.library_dir)).load()
    for p in problems:
        log.warning("model library: %s", p)
    log.info("models: %s", ", ".join(m.name for m in models) or "none")
    cell_sim = start_sim(settings, timeout_s=60.0, **({} if seed is None else {"seed": int(seed)})) \
        if sim else None
    cell = control = server = None
    stop_reason: list[str] = []
    try:
        ep = resolve_endpoints(settings, cell_sim)
        cell = build_cell(settings, camera=ep.camera, calibration=calibration, models=models,
                          log=say)
        control = CellControl(cell.sequence, cell.vision[1], cell.robot, cell.gripper,
                              camera_ok=cell.camera_ok, models=lambda: models)
        control.log.connect(say)
        run_log = RunLog()

        def logged(res) -> None:
            try:
                run_log.append(res.to_row())
            except RunLogError as exc:
                log.error("run log: %s", exc)
        cell.sequence.finished.connect(logged)
        o = settings.opcua
        server = CellServer(control, endpoint=o.endpoint, security=o.security,
                            data_dir=data_dir(), allow_anonymous=o.allow_anonymous)
        server.log.connect(say)
        server.clients_changed.connect(lambda c: log.info("sessions: %s", ", ".join(c) or "none"))
        server.begin()
        cell.connect(ep.robot, ep.gripper)
        try:
            endpoint = server.wait_started()
        except ServerConfigError as exc:
            print(f"gripsight serve: {exc}", file=sys.stderr)
            return 1
        try:
            cell.wait_ready(20.0)
        except RuntimeError as exc:
            log.warning("%s; serving anyway (State is Preoperational until it is)", exc)
        state = control.state()
        ready = {"endpoint": endpoint, "state": state[0], "security": o.security,
                 "pid": os.getpid(), "models": [m.name for m in models]}
        if cell_sim is not None:
            ready["sim"] = cell_sim.endpoints
        sys.stdout.write(json.dumps(ready) + "\n")
        sys.stdout.flush()
        log.info("serving %s (%s), state %s", endpoint, o.security, state[0])

        def on_signal(signum, _frame):
            stop_reason.append(signal.Signals(signum).name)
            app.quit()
        old = {s: signal.signal(s, on_signal) for s in (signal.SIGTERM, signal.SIGINT)}
        wake = QtCore.QTimer()  # lets Python run its signal handlers inside Qt's loop
        wake.timeout.connect(lambda: None)
        wake.start(100)
        try:
            app.exec()
        finally:
            wake.stop()
            for s, h in old.items():
                signal.signal(s, h)
        log.info("%s: stopping", stop_reason[0] if stop_reason else "event loop ended")
        return 0
    finally:
        if control is not None:
            running = cell.sequence.running
            control.shutdown("the cell service is stopping")
            if running:
                log.info("the running cycle was stopped and the robot told to STOP")
            t = time.monotonic()
            while time.monotonic() - t < 0.3:  # let the STOP reach the robot
                app.processEvents()
                time.sleep(0.01)
        if server is not None:
            server.stop()
        if cell is not None:
            cell.close()
        if cell_sim is not None:
            cell_sim.stop()
        log.info("stopped")
