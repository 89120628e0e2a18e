"""The simulated Universal Robots controller: RTDE, the secondary interface and the Dashboard
server, on the standard ports of a free loopback address, moving the cell's arm.

    RTDE        30004  handshake V, v, O, S; then data packages at the client's frequency
    secondary   30002  URScript programs (the subset of services.robot.ur.script)
    Dashboard   29999  power, brakes, protective stop, popups, modes, remote control

``ur_rtde``'s RTDE client always connects to port 30004, so the controller binds the
standard ports on a free ``127.0.0.N`` (N >= 2; Linux routes all of 127.0.0.0/8), never
beyond loopback, and several simulators run side by side. The arm is the cell's
(:class:`services.sim.robot_server.ArmMotion`): the camera, the gripper and the objects
behave as with the line-protocol controller.

Controller state, as on a real arm: robot mode (POWER_OFF, POWER_ON, IDLE with the brakes
on, RUNNING), safety mode (NORMAL, PROTECTIVE_STOP, SAFEGUARD_STOP, ROBOT_EMERGENCY_STOP),
remote or local control (an e-Series arm in local control runs no program sent to
30002), the program (runtime state PLAYING or STOPPED) and the output registers the
programs write. A new program replaces the running one. A program runs only with the arm
RUNNING, the safety mode NORMAL and remote control on; a line outside the subset is a
compile error and the program does not start. The simulator models the flange, not the
joints: ``actual_q`` and the other joint outputs are ``NOT_FOUND``.

Control-port commands (``services.sim.control``): ``ur_reset``, ``ur_fault`` (protective stop,
emergency stop and its release, safeguard stop and its release), ``ur_state`` (read;
power off, local/remote control, how long a protective stop stays locked),
``ur_drop_rtde`` (close the RTDE connections), ``ur_inject_rtde`` (raw bytes to the RTDE
clients).
"""

from __future__ import annotations

import logging
import math
import select
import socket
import threading
import time

import numpy as np

from services.geometry import invert
from services.robot.ur import dashboard as db
from services.robot.ur import rtde
from services.robot.ur import script as us
from services.sim.robot_server import (
    MAX_SPEED_MM_S,
    UPDATE_HZ,
    ArmMotion,
    plan_linear,
    reach_problem,
)

__all__ = ["URController", "RTDE_PORT", "SECONDARY_PORT", "DASHBOARD_PORT", "VERSION",
           "free_loopback_host"]

log = logging.getLogger("gripsight.sim.ur")

RTDE_PORT, SECONDARY_PORT, DASHBOARD_PORT = 30004, 30002, 29999
VERSION = (5, 11, 1, 108318)  # an e-Series controller: RTDE up to 500 Hz
POLYSCOPE = "URSoftware 5.11.1.108318 (Mar 29 2022)"
MAX_RTDE_HZ = 500.0
POWER_ON_S = 0.3   # POWER_OFF -> POWER_ON -> IDLE
BRAKE_RELEASE_S = 0.3
PROTECTIVE_LOCK_S = 5.0  # e-Series: unlock refused until 5 s after the stop
_SEND_TIMEOUT_S = 2.0

RUNNING, POWER_OFF, POWER_ON, IDLE = 7, 3, 4, 5
NORMAL, PROTECTIVE, SAFEGUARD, ROBOT_ESTOP = 1, 3, 5, 7
PLAYING, STOPPED = 2, 1
_UNMODELLED = frozenset({"actual_q", "actual_qd", "target_q"})


def free_loopback_host(ports=(RTDE_PORT, SECONDARY_PORT, DASHBOARD_PORT), *,
                       first: int = 2, last: int = 254) -> str:
    """The first ``127.0.0.N`` on which every port of ``ports`` can be bound."""
    for n in range(first, last + 1):
        host = f"127.0.0.{n}"
        socks = []
        try:
            for port in ports:
                s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                socks.append(s)
                s.bind((host, port))
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
        return host
    raise OSError(f"no 127.0.0.N (N = {first}..{last}) has ports {ports} free")


class _Client:
    """One accepted connection; ``send`` is safe from several threads."""

    def __init__(self, sock: socket.socket, peer) -> None:
        self.sock, self.peer = sock, peer
        self._lock = threading.Lock()
        self.closed = False

    def send(self, data: bytes) -> bool:
        with self._lock:
            if self.closed:
                return False
            try:
                self.sock.sendall(data)
                return True
            except OSError:
                self.closed = True
                return False

    def close(self) -> None:
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


class _Listener:
    """A listening socket whose every client is served by ``serve(client)`` in a thread."""

    def __init__(self, name: str, host: str, port: int, serve) -> None:
        self.name, self._serve = name, serve
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.clients: set[_Client] = set()
        self._lock = threading.Lock()
        self.threads: list[threading.Thread] = []
        t = threading.Thread(target=self._accept, name=f"sim-ur-{name}-accept", daemon=True)
        t.start()
        self.threads.append(t)

    def _accept(self) -> None:
        while True:
            try:
                sock, peer = self.sock.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(_SEND_TIMEOUT_S)
            client = _Client(sock, peer)
            with self._lock:
                self.clients.add(client)
            t = threading.Thread(target=self._run, args=(client,), name=f"sim-ur-{self.name}",
                                 daemon=True)
            t.start()
            self.threads = [x for x in self.threads if x.is_alive()] + [t]
            log.info("ur %s client connected from %s:%d", self.name, *peer[:2])

    def _run(self, client: _Client) -> None:
        try:
            self._serve(client)
        except Exception:
            log.exception("ur %s: internal error", self.name)
        finally:
            with self._lock:
                self.clients.discard(client)
            client.close()
            log.info("ur %s client %s:%d disconnected", self.name, *client.peer[:2])

    def drop_clients(self) -> int:
        with self._lock:
            clients, self.clients = list(self.clients), set()
        for c in clients:
            c.close()
        return len(clients)

    def close(self) -> None:
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()
        self.drop_clients()
        for t in self.threads:
            if t is not threading.current_thread():
                t.join(1.0)


def _recv(client: _Client) -> bytes | None:
    """Bytes from the client, b"" on a timeout, None when the connection is gone."""
    try:
        data = client.sock.recv(65536)
    except TimeoutError:
        return None if client.closed else b""
    except OSError:
        return None
    return data or None


class URController:
    """The controller. Built by the cell as ``URController(cell, host=, port=)``.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        ``lock`` guards the world and this controller's state; ``world`` is the arm.
    host : str
        ``"127.0.0.1"`` (the cell's default): the first free ``127.0.0.N`` (N >= 2) with
        the standard ports free. Any other loopback address: used as given.
    port : int
        The RTDE port; 0 the standard 30004 (and the other two standard ports). Any other
        value puts RTDE there and the secondary and Dashboard servers on free ports.
    """

    def __init__(self, cell, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self._cell = cell
        self._host_wanted, self._port_wanted = host, int(port)
        self.host = host
        self.ports = {"rtde": RTDE_PORT, "secondary": SECONDARY_PORT, "dashboard": DASHBOARD_PORT}
        if self._port_wanted:
            self.ports = {"rtde": self._port_wanted, "secondary": 0, "dashboard": 0}
        self._listeners: dict[str, _Listener] = {}
        self._muted = threading.Event()
        self._t_start = time.monotonic()
        # controller state, under cell.lock
        self.robot_mode = RUNNING
        self.safety_mode = NORMAL
        self.remote_control = True
        self.protective_lock_s = PROTECTIVE_LOCK_S
        self._protective_at = -math.inf
        self._popup = ""
        self._tcp = np.eye(4)  # flange -> TCP
        self._registers = {i: 0 for i in range(48)}
        self._motion: ArmMotion | None = None
        self._program: tuple[str, threading.Event, threading.Thread] | None = None
        self._runtime = STOPPED
        self._mode_timer: threading.Timer | None = None
        self._recipes = 0

    # --- life cycle (the cell's robot contract) ----------------------------------------

    @property
    def port(self) -> int:
        return self.ports["rtde"]

    def endpoint(self) -> dict:
        return {"kind": "ur", "host": self.host, **self.ports}

    @property
    def up(self) -> bool:
        return bool(self._listeners)

    @property
    def muted(self) -> bool:
        return self._muted.is_set()

    @property
    def moving(self) -> bool:
        return self._motion is not None

    def set_muted(self, muted: bool) -> None:
        """Mute: connections stay open, nothing is answered or streamed, no program runs."""
        (self._muted.set if muted else self._muted.clear)()
        log.info("ur controller %s", "muted" if muted else "answering again")

    def start(self) -> None:
        self.bring_up()

    def bring_up(self) -> None:
        if self._listeners:
            return
        if self._host_wanted == "127.0.0.1" and not self._port_wanted and self.host == "127.0.0.1":
            self.host = free_loopback_host()
        serve = {"rtde": self._serve_rtde, "secondary": self._serve_secondary,
                 "dashboard": self._serve_dashboard}
        try:
            for name in ("rtde", "secondary", "dashboard"):
                lst = _Listener(name, self.host, self.ports[name], serve[name])
                self._listeners[name] = lst
                self.ports[name] = lst.port
        except OSError:
            self._close_listeners()
            raise
        log.info("ur controller on %s: rtde %d, secondary %d, dashboard %d", self.host,
                 self.ports["rtde"], self.ports["secondary"], self.ports["dashboard"])

    def _close_listeners(self) -> None:
        listeners, self._listeners = list(self._listeners.values()), {}
        for lst in listeners:
            lst.close()

    def take_down(self) -> None:
        """Power loss of the controller's network: every server and connection closes; the
        running program ends and the arm stops where it is."""
        self._end_program("controller down")
        self._close_listeners()
        log.info("ur controller down")

    def stop(self) -> None:
        self.take_down()
        if self._mode_timer is not None:
            self._mode_timer.cancel()

    def teleport(self, t_base_flange: np.ndarray, *, why: str) -> None:
        problem = reach_problem(np.asarray(t_base_flange, dtype=float)[:3, 3])
        if problem:
            raise ValueError(f"cannot teleport there: {problem}")
        self._end_program(why)
        with self._cell.lock:
            self._cell.world.set_flange(t_base_flange)

    # --- faults and modes (control port) -----------------------------------------------

    def fault(self, what: str) -> dict:
        """Inject ``protective_stop``, ``emergency_stop``, ``release_emergency_stop``,
        ``safeguard_stop`` or ``release_safeguard_stop``."""
        with self._cell.lock:
            if what == "protective_stop":
                if self.safety_mode != NORMAL:
                    raise ValueError(f"protective stop: the safety mode is "
                                     f"{rtde.SAFETY_MODES[self.safety_mode]}, not NORMAL")
                self.safety_mode, self._protective_at = PROTECTIVE, time.monotonic()
                self._popup = "Protective Stop: C153A1 collision detected (injected)"
            elif what == "emergency_stop":
                self.safety_mode, self.robot_mode = ROBOT_ESTOP, POWER_OFF
                self._popup = "Emergency stop: the robot emergency stop was pressed (injected)"
            elif what == "release_emergency_stop":
                if self.safety_mode != ROBOT_ESTOP:
                    raise ValueError("release_emergency_stop: no emergency stop is active")
                self.safety_mode = NORMAL  # the arm stays powered off until power on
            elif what == "safeguard_stop":
                self.safety_mode = SAFEGUARD
            elif what == "release_safeguard_stop":
                if self.safety_mode != SAFEGUARD:
                    raise ValueError("release_safeguard_stop: no safeguard stop is active")
                self.safety_mode = NORMAL
            else:
                raise ValueError(f"unknown fault {what!r} (protective_stop, emergency_stop, "
                                 "release_emergency_stop, safeguard_stop, "
                                 "release_safeguard_stop)")
        if what in ("protective_stop", "emergency_stop", "safeguard_stop"):
            self._end_program(what.replace("_", " "))
        log.warning("ur: %s", what.replace("_", " "))
        return self.state()

    def set_state(self, *, power: str | None = None, remote: bool | None = None,
                  protective_lock_s: float | None = None) -> dict:
        with self._cell.lock:
            if power is not None:
                if power != "off":
                    raise ValueError(f"power: only 'off' is set here (power on is the "
                                     f"Dashboard's), got {power!r}")
                self.robot_mode = POWER_OFF
            if remote is not None:
                self.remote_control = bool(remote)
            if protective_lock_s is not None:
                self.protective_lock_s = float(protective_lock_s)
        if power == "off":
            self._end_program("powered off")
        return self.state()

    def reset(self) -> dict:
        """Test set-up: powered, brakes released, safety NORMAL, remote control, the
        default protective-stop lock, no program running."""
        self._end_program("reset (control port)")
        with self._cell.lock:
            self.robot_mode, self.safety_mode, self.remote_control = RUNNING, NORMAL, True
            self.protective_lock_s, self._popup = PROTECTIVE_LOCK_S, ""
        return self.state()

    def state(self) -> dict:
        with self._cell.lock:
            return {"robot_mode": rtde.ROBOT_MODES[self.robot_mode],
                    "safety_mode": rtde.SAFETY_MODES[self.safety_mode],
                    "runtime_state": rtde.RUNTIME_STATES[self._runtime],
                    "remote_control": self.remote_control, "popup": self._popup,
                    "program": self._program[0] if self._program else "",
                    "registers": {"24": self._registers[24], "25": self._registers[25]},
                    "host": self.host, **self.ports}

    def drop_rtde(self) -> int:
        lst = self._listeners.get("rtde")
        return lst.drop_clients() if lst else 0

    def inject_rtde(self, data: bytes) -> int:
        lst = self._listeners.get("rtde")
        clients = list(lst.clients) if lst else []
        for c in clients:
            c.send(data)
        return len(clients)

    # --- the arm and the program -------------------------------------------------------

    def _end_program(self, why: str) -> None:
        """Stop the motion where the arm is and end the running program (no lock held)."""
        with self._cell.lock:
            m, self._motion = self._motion, None
            if m is not None:
                t, _ = m.at(time.monotonic())
                self._cell.world.set_flange(t)
            prog = self._program
        if prog is not None:
            prog[1].set()
            if prog[2] is not threading.current_thread():
                prog[2].join(1.0)
            log.info("ur: program %s ended: %s", prog[0], why)

    def _can_run(self) -> str | None:
        if not self.remote_control:
            return "the controller is in local control"
        if self.robot_mode != RUNNING:
            return f"robot mode is {rtde.ROBOT_MODES[self.robot_mode]}"
        if self.safety_mode != NORMAL:
            return f"safety mode is {rtde.SAFETY_MODES[self.safety_mode]}"
        return None

    def _submit(self, text: str) -> None:
        try:
            prog = us.parse_program(text)
        except us.ScriptError as exc:
            log.warning("ur: compile error, program not started: %s", exc)
            return
        with self._cell.lock:
            why = self._can_run()
        if why:
            log.warning("ur: program %s not started: %s", prog.name, why)
            return
        self._end_program(f"replaced by {prog.name}")
        cancel = threading.Event()
        t = threading.Thread(target=self._run, args=(prog, cancel), name="sim-ur-program",
                             daemon=True)
        with self._cell.lock:
            self._program = (prog.name, cancel, t)
            self._runtime = PLAYING
        t.start()

    def _run(self, prog: us.Program, cancel: threading.Event) -> None:
        log.info("ur: program %s started (%d statements)", prog.name, len(prog.body))
        ended = "finished"
        try:
            for st in prog.body:
                if cancel.is_set():
                    ended = "stopped"
                    break
                problem = self._statement(st, cancel)
                if problem:
                    ended = f"runtime error, line {st.line}: {problem}"
                    log.warning("ur: program %s: %s", prog.name, ended)
                    break
        finally:
            with self._cell.lock:
                if self._program is not None and self._program[1] is cancel:
                    self._program = None
                    self._runtime = STOPPED
                    self._motion = None
            log.info("ur: program %s %s", prog.name, ended)

    def _statement(self, st: us.Statement, cancel: threading.Event) -> str | None:
        name, args = st.name, st.args
        if name == "set_tcp":
            with self._cell.lock:
                self._tcp = _ur_matrix(args[0])
        elif name == "write_output_integer_register":
            reg, value = int(args[0]), int(args[1])
            if not 0 <= reg < 48:
                return f"register {reg} is not 0..47"
            with self._cell.lock:
                self._registers[reg] = value
        elif name == "textmsg":
            log.info("ur textmsg: %s", args[0])
        elif name == "sleep":
            cancel.wait(args[0])
        elif name in ("stopl", "stopj"):
            with self._cell.lock:
                m, self._motion = self._motion, None
                if m is not None:
                    self._cell.world.set_flange(m.at(time.monotonic())[0])
        else:  # movel, movej (simulated as a straight line at v)
            return self._move(st, cancel)
        return None

    def _move(self, st: us.Statement, cancel: threading.Event) -> str | None:
        speed = min(st.kw("v", 0.25) * 1000.0, MAX_SPEED_MM_S)
        if speed <= 0:
            return f"{st.name}: v must be positive"
        with self._cell.lock:
            target = _ur_matrix(st.args[0]) @ invert(self._tcp)
            plan = plan_linear(self._cell.world.T_base_flange.copy(), target, speed)
            if isinstance(plan, str):
                return f"{st.name}: target not reachable ({plan})"
            self._motion = plan
        period = 1.0 / UPDATE_HZ
        while True:
            with self._cell.lock:
                if self._motion is not plan:
                    return "motion stopped"
                t, finished = plan.at(time.monotonic())
                self._cell.world.set_flange(t)
                if finished:
                    self._motion = None
                    return None
            if cancel.wait(period):
                return "motion stopped"

    # --- RTDE ----------------------------------------------------------------------------

    def _values(self) -> dict:
        """Every output this controller offers, now (cell lock held by the caller)."""
        now = time.monotonic()
        flange = self._cell.world.T_base_flange
        tcp = flange @ self._tcp
        lin, ang = (self._motion.velocity(now) if self._motion is not None
                    else (np.zeros(3), np.zeros(3)))
        lin = lin + np.cross(ang, flange[:3, :3] @ self._tcp[:3, 3])
        rv = us.rotation_vector(tcp[:3, :3])
        pose = (*(tcp[:3, 3] / 1000.0), *rv)
        speed = (*(lin / 1000.0), *ang)
        target = pose
        if self._motion is not None:
            tt = np.eye(4)
            tt[:3, :3] = self._motion.r0 @ us.rotation_matrix(self._motion.rvec)
            tt[:3, 3] = self._motion.p1
            tt = tt @ self._tcp
            target = (*(tt[:3, 3] / 1000.0), *us.rotation_vector(tt[:3, :3]))
        powered = self.robot_mode in (POWER_ON, IDLE, RUNNING)
        safety_bits = {NORMAL: 1, PROTECTIVE: 1 << 2, SAFEGUARD: 1 << 4,
                       ROBOT_ESTOP: (1 << 6) | (1 << 7)}[self.safety_mode]
        out = {"timestamp": now - self._t_start, "actual_TCP_pose": pose,
               "actual_TCP_speed": speed, "target_TCP_pose": target, "target_TCP_speed": speed,
               "robot_mode": self.robot_mode, "safety_mode": self.safety_mode,
               "safety_status": self.safety_mode, "runtime_state": self._runtime,
               "speed_scaling": 1.0, "target_speed_fraction": 1.0,
               "robot_status_bits": int(powered) | (int(self._runtime == PLAYING) << 1),
               "safety_status_bits": safety_bits}
        for i, v in self._registers.items():
            out[f"output_int_register_{i}"] = v
            out[f"output_double_register_{i}"] = 0.0
        return out

    def _serve_rtde(self, client: _Client) -> None:
        framer = rtde.RTDEFramer()
        recipe: rtde.Recipe | None = None
        period, streaming, next_at = 1.0 / 125.0, False, 0.0
        while not client.closed:
            wait = max(0.0, next_at - time.monotonic()) if streaming else 0.5
            try:
                readable, _, _ = select.select([client.sock], [], [], wait)
            except (OSError, ValueError):
                return
            data = _recv(client) if readable else b""
            if data is None:
                return
            for item in framer.feed(data):
                if self._muted.is_set():
                    continue
                if isinstance(item, rtde.RTDEError):
                    log.warning("ur rtde: %s", item)
                    continue
                try:
                    msg = rtde.decode_client(item)
                except rtde.RTDEError as exc:
                    log.warning("ur rtde: refused packet: %s", exc)
                    continue
                if isinstance(msg, rtde.RequestProtocolVersion):
                    client.send(rtde.encode(rtde.ProtocolVersionReply(msg.version in (1, 2))))
                elif isinstance(msg, rtde.GetControllerVersion):
                    client.send(rtde.encode(rtde.ControllerVersion(*VERSION)))
                elif isinstance(msg, rtde.SetupOutputs):
                    reply, recipe = self._setup(msg)
                    client.send(rtde.encode(reply))
                    if recipe is not None:
                        period = 1.0 / msg.frequency
                elif isinstance(msg, rtde.Start):
                    streaming = recipe is not None
                    client.send(rtde.encode(rtde.StartReply(streaming)))
                    next_at = time.monotonic()
                elif isinstance(msg, rtde.Pause):
                    streaming = False
                    client.send(rtde.encode(rtde.PauseReply(True)))
            if streaming and time.monotonic() >= next_at:
                if not self._muted.is_set():
                    with self._cell.lock:
                        values = self._values()
                    if not client.send(rtde.encode_data(recipe, values)):
                        return
                next_at = max(next_at + period, time.monotonic() - period)

    def _setup(self, msg: rtde.SetupOutputs) -> tuple[rtde.OutputSetup, rtde.Recipe | None]:
        """The reply to an output setup, and the recipe (None when it cannot be served:
        a name not offered, or a rate above the controller's)."""
        types = tuple("NOT_FOUND" if n in _UNMODELLED else rtde.VARIABLE_TYPES.get(n, "NOT_FOUND")
                      for n in msg.names)
        self._recipes = self._recipes % 255 + 1
        if "NOT_FOUND" in types or msg.frequency > MAX_RTDE_HZ:
            missing = [n for n, t in zip(msg.names, types, strict=True) if t == "NOT_FOUND"]
            log.warning("ur rtde: output setup refused (not found: %s; %g Hz)", missing,
                        msg.frequency)
            return rtde.OutputSetup(0, types), None
        return rtde.OutputSetup(self._recipes, types), rtde.Recipe(self._recipes, msg.names, types)

    # --- secondary interface -----------------------------------------------------------

    def _serve_secondary(self, client: _Client) -> None:
        buf, program = b"", None
        while not client.closed:
            data = _recv(client)
            if data is None:
                return
            if not data:
                continue
            buf += data
            while b"\n" in buf:
                raw, buf = buf.split(b"\n", 1)
                line = raw.decode("utf-8", "replace")
                if self._muted.is_set():
                    continue
                stripped = line.strip()
                if program is None:
                    if stripped.startswith(("def ", "sec ")):
                        program = [line]
                    elif stripped:  # a single statement is a one-line program
                        self._submit(f"def gripsight_line():\n{line}\nend\n")
                else:
                    program.append(line)
                    if stripped == "end" and not line.startswith((" ", "\t")):
                        self._submit("\n".join(program) + "\n")
                        program = None
            if len(buf) > 65536:
                log.warning("ur secondary: line longer than 64 kB discarded")
                buf = b""

    # --- Dashboard server --------------------------------------------------------------

    def _serve_dashboard(self, client: _Client) -> None:
        client.send((db.WELCOME + "\n").encode())
        splitter = db.LineSplitter()
        while not client.closed:
            data = _recv(client)
            if data is None:
                return
            for item in splitter.feed(data):
                if self._muted.is_set():
                    continue
                if isinstance(item, db.DashboardError):
                    client.send(b"could not understand: the line is too long\n")
                    continue
                text = item.decode("utf-8", "replace").strip()
                reply = self._dashboard(text)
                client.send((reply + "\n").encode("utf-8"))
                if text == "quit":
                    return

    def _later(self, delay: float, fn) -> None:
        if self._mode_timer is not None:
            self._mode_timer.cancel()
        self._mode_timer = threading.Timer(delay, fn)
        self._mode_timer.daemon = True
        self._mode_timer.start()

    def _to_mode(self, mode: int, then=None) -> None:
        with self._cell.lock:
            if self.safety_mode == ROBOT_ESTOP:
                return
            self.robot_mode = mode
        if then is not None:
            then()

    def _dashboard(self, cmd: str) -> str:
        c = cmd.lower()
        with self._cell.lock:
            mode, safety, remote = self.robot_mode, self.safety_mode, self.remote_control
            if c == "robotmode":
                return f"Robotmode: {rtde.ROBOT_MODES[mode]}"
            if c == "safetymode":
                return f"Safetymode: {rtde.SAFETY_MODES[safety]}"
            if c == "safetystatus":
                return f"Safetystatus: {rtde.SAFETY_MODES[safety]}"
            if c == "is in remote control":
                return "true" if remote else "false"
            if c == "polyscopeversion":
                return POLYSCOPE
            if c == "running":
                return f"Program running: {'true' if self._program else 'false'}"
            if c == "quit":
                return "Disconnected"
            if c == "close popup":
                return "closing popup"
            if c == "close safety popup":
                self._popup = ""
                return "closing safety popup"
        if c in ("power on", "power off", "brake release", "unlock protective stop", "stop") \
                and not remote:
            return "Command is not allowed due to local control mode"
        if c == "power on":
            if safety == ROBOT_ESTOP:
                return "Cannot power on: the robot is emergency stopped"
            if mode == POWER_OFF:
                with self._cell.lock:
                    self.robot_mode = POWER_ON
                self._later(POWER_ON_S, lambda: self._to_mode(IDLE))
            return "Powering on"
        if c == "power off":
            self._end_program("powered off")
            with self._cell.lock:
                self.robot_mode = POWER_OFF
            return "Powering off"
        if c == "brake release":
            if safety == ROBOT_ESTOP:
                return "Cannot release the brakes: the robot is emergency stopped"
            if mode == POWER_OFF:  # brake release powers the arm on first
                with self._cell.lock:
                    self.robot_mode = POWER_ON
                self._later(POWER_ON_S, lambda: self._to_mode(
                    IDLE, lambda: self._later(BRAKE_RELEASE_S, lambda: self._to_mode(RUNNING))))
            elif mode in (POWER_ON, IDLE):
                self._later(BRAKE_RELEASE_S, lambda: self._to_mode(RUNNING))
            return "Brake releasing"
        if c == "unlock protective stop":
            with self._cell.lock:
                if self.safety_mode != PROTECTIVE:
                    return "Cannot unlock protective stop, safety mode is not protective stop"
                if time.monotonic() - self._protective_at < self.protective_lock_s:
                    return (f"Cannot unlock protective stop until {self.protective_lock_s:g}s "
                            "after occurrence. Always inspect cause of protective stop "
                            "before unlocking")
                self.safety_mode = NORMAL
                self._popup = ""
            return "Protective stop releasing"
        if c == "stop":
            if self._program is None:
                return "Failed to execute: stop"
            self._end_program("stopped from the Dashboard")
            return "Stopped"
        return f"could not understand: '{cmd}'"


def _ur_matrix(values) -> np.ndarray:
    """(4, 4) mm transform of a UR pose (m, rotation vector)."""
    t = np.eye(4)
    t[:3, :3] = us.rotation_matrix(values[3:])
    t[:3, 3] = np.asarray(values[:3], dtype=float) * 1000.0
    return t
