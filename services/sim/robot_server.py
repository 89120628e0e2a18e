"""The simulated robot controller: a TCP server speaking :mod:`services.robot.protocol`.

The arm is modelled by its flange pose only. A ``MOVEL`` interpolates the position
linearly at the commanded speed and the rotation by slerp (geodesic on SO(3), through
the rotation vector of ``R0^T R1``) at :data:`MAX_ROT_DEG_S`; the motion lasts the
longer of the two, and the pose is updated at :data:`UPDATE_HZ`, so the camera sees
the motion. Motion state is shared by all connections; ids are checked per connection.

Reach: a flange position ``p`` is reachable when ``REACH_MIN_MM <= |p - SHOULDER| <=
REACH_MAX_MM`` and ``p_z >= MIN_Z_MM``; a straight path that would cross the inner
dead zone is refused too.

The server can be taken down (listening socket and all connections closed, motion
frozen where it is, as on a power loss) and brought up again on the same port. It can
also be muted: connections stay open, but every request is discarded unanswered and
nothing is sent (a controller whose command interpreter hangs, or a network that drops
the traffic without closing the connection).
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np

from services.geometry import Pose, matrix_to_pose, pose_to_matrix
from services.robot import protocol as rp

__all__ = ["RobotServer", "reach_problem", "ArmMotion", "plan_linear", "SHOULDER_MM", "REACH_MIN_MM", "REACH_MAX_MM",
           "MIN_Z_MM", "MAX_SPEED_MM_S", "MAX_ROT_DEG_S", "UPDATE_HZ"]

log = logging.getLogger("gripsight.sim.robot")

SHOULDER_MM = np.array([0.0, 0.0, 350.0])
REACH_MIN_MM = 250.0
REACH_MAX_MM = 900.0
MIN_Z_MM = 20.0
MAX_SPEED_MM_S = 1000.0
MAX_ROT_DEG_S = 90.0
UPDATE_HZ = 125.0
_SEND_TIMEOUT_S = 5.0


def reach_problem(p: np.ndarray, start: np.ndarray | None = None) -> str | None:
    """Why flange position ``p`` (and the straight path from ``start``) is unreachable.

    Returns ``None`` when reachable, else a one-line reason.
    """
    p = np.asarray(p, dtype=float)
    r = float(np.linalg.norm(p - SHOULDER_MM))
    if p[2] < MIN_Z_MM:
        return f"flange z {p[2]:.1f} mm is below {MIN_Z_MM:.0f} mm"
    if r < REACH_MIN_MM:
        return f"target {r:.1f} mm from the shoulder, inside the {REACH_MIN_MM:.0f} mm dead zone"
    if r > REACH_MAX_MM:
        return f"target {r:.1f} mm from the shoulder, beyond the {REACH_MAX_MM:.0f} mm reach"
    if start is not None:
        a = np.asarray(start, dtype=float) - SHOULDER_MM
        d = p - np.asarray(start, dtype=float)
        dd = float(d @ d)
        s = 0.0 if dd == 0 else float(np.clip(-(a @ d) / dd, 0.0, 1.0))
        closest = float(np.linalg.norm(a + s * d))
        if closest < REACH_MIN_MM:
            return (f"the straight path passes {closest:.1f} mm from the shoulder, inside the "
                    f"{REACH_MIN_MM:.0f} mm dead zone")
    return None


@dataclass
class ArmMotion:
    """One straight-line flange motion of the simulated arm (shared by every controller
    kind): the position is interpolated linearly, the rotation by slerp, over
    ``duration`` seconds from ``t0`` (monotonic)."""

    t0: float
    duration: float
    p0: np.ndarray
    p1: np.ndarray
    r0: np.ndarray
    rvec: np.ndarray  # rotation vector of R0^T R1, radians

    def at(self, now: float) -> tuple[np.ndarray, bool]:
        s = 1.0 if self.duration <= 0 else min(1.0, max(0.0, (now - self.t0) / self.duration))
        t = np.eye(4)
        t[:3, 3] = self.p0 + s * (self.p1 - self.p0)
        rs, _ = cv2.Rodrigues(self.rvec * s)
        t[:3, :3] = self.r0 @ rs
        return t, s >= 1.0

    def velocity(self, now: float) -> tuple[np.ndarray, np.ndarray]:
        """Flange (linear mm/s, angular rad/s) in the base frame at ``now``."""
        if self.duration <= 0 or not 0.0 <= now - self.t0 < self.duration:
            return np.zeros(3), np.zeros(3)
        return (self.p1 - self.p0) / self.duration, self.r0 @ self.rvec / self.duration


def plan_linear(start: np.ndarray, target: np.ndarray, speed_mm_s: float, *,
                t0: float | None = None) -> ArmMotion | str:
    """The motion from flange pose ``start`` to ``target`` ((4, 4) each) at ``speed_mm_s``
    (rotation at :data:`MAX_ROT_DEG_S`; the longer of the two), or why it is unreachable."""
    problem = reach_problem(target[:3, 3], start[:3, 3])
    if problem is not None:
        return problem
    rvec, _ = cv2.Rodrigues(start[:3, :3].T @ target[:3, :3])
    rvec = rvec.ravel()
    dist = float(np.linalg.norm(target[:3, 3] - start[:3, 3]))
    angle = math.degrees(float(np.linalg.norm(rvec)))
    duration = max(dist / speed_mm_s, angle / MAX_ROT_DEG_S)
    return ArmMotion(time.monotonic() if t0 is None else t0, duration, start[:3, 3].copy(),
                     target[:3, 3].copy(), start[:3, :3].copy(), rvec)


@dataclass
class _Motion:
    """A line-protocol motion: the arm's motion and who to tell when it ends."""

    id: int
    conn: _Connection
    arm: ArmMotion
    ok_sent: threading.Event

    @property
    def duration(self) -> float:
        return self.arm.duration

    def at(self, now: float) -> tuple[np.ndarray, bool]:
        return self.arm.at(now)


class _Connection:
    def __init__(self, sock: socket.socket, peer, muted: threading.Event) -> None:
        self.sock = sock
        self.peer = peer
        self.muted = muted
        self.used_ids: set[int] = set()
        self._send_lock = threading.Lock()
        self.closed = False

    def send(self, reply: rp.Reply) -> None:
        data = rp.encode_reply(reply)
        with self._send_lock:
            if self.closed or self.muted.is_set():
                return
            try:
                self.sock.sendall(data)
            except OSError:
                self.closed = True

    def close(self) -> None:
        self.closed = True
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self.sock.close()


def _ascii(text: str, limit: int = 160) -> str:
    out = "".join(c if 32 <= ord(c) < 127 else "?" for c in text)
    return out[:limit]


_ERROR_CODE = {rp.UnknownCommand: rp.ErrorCode.UNKNOWN_COMMAND,
               rp.BadArgument: rp.ErrorCode.BAD_ARGUMENT}


def _salvage_id(line: bytes) -> int:
    """The id of a malformed line when it can be read, else 0."""
    tok = line.split(None, 1)[0] if line.split() else b""
    if tok.isdigit() and len(tok) <= 10 and 0 < int(tok) <= rp.MAX_ID:
        return int(tok)
    return 0


class RobotServer:
    """The controller: a listening socket, one thread per client and a motion thread.

    Parameters
    ----------
    cell : services.sim.cell.Cell
        Gives ``lock`` (held while reading or changing motion and world state) and
        ``world`` (whose ``T_base_flange`` this server drives).
    host : str
    port : int
        0 picks an ephemeral port on the first :meth:`start`; later restarts reuse it.
    """

    def __init__(self, cell, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self._cell = cell
        self.host = host
        self.port = int(port)
        self._listener: socket.socket | None = None
        self._conns: set[_Connection] = set()
        self._threads: list[threading.Thread] = []
        self._motion: _Motion | None = None
        self._wake = threading.Event()
        self._quit = threading.Event()
        self._muted = threading.Event()
        self._motion_thread: threading.Thread | None = None

    # --- life cycle --------------------------------------------------------------------

    def endpoint(self) -> list:
        """The ``--ready-json`` robot entry: ``[host, port]`` of the line protocol."""
        return [self.host, self.port]

    @property
    def up(self) -> bool:
        return self._listener is not None

    @property
    def muted(self) -> bool:
        return self._muted.is_set()

    def set_muted(self, muted: bool) -> None:
        """Mute (discard every request unanswered, send nothing, keep the connections
        open) or unmute. A motion under way goes on; its DONE is not sent while muted."""
        if muted:
            self._muted.set()
        else:
            self._muted.clear()
        log.info("robot controller %s", "muted" if muted else "answering again")

    def start(self) -> None:
        """Start the motion thread (once) and bring the server up."""
        if self._motion_thread is None:
            self._motion_thread = threading.Thread(target=self._motion_loop, name="sim-robot-motion",
                                                   daemon=True)
            self._motion_thread.start()
        self.bring_up()

    def bring_up(self) -> None:
        if self._listener is not None:
            return
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((self.host, self.port))
        s.listen(8)
        self.port = s.getsockname()[1]
        self._listener = s
        t = threading.Thread(target=self._accept_loop, args=(s,), name="sim-robot-accept",
                             daemon=True)
        t.start()
        self._threads.append(t)
        log.info("robot controller listening on %s:%d", self.host, self.port)

    def take_down(self) -> None:
        """Power loss: close the listener and every connection; the arm stops where it is."""
        with self._cell.lock:
            self._freeze_motion()
            listener, self._listener = self._listener, None
            conns, self._conns = list(self._conns), set()
        if listener is not None:
            try:
                listener.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            listener.close()
        for c in conns:
            c.close()
        self._join_finished(timeout=1.0)
        log.info("robot controller down (%d connections closed)", len(conns))

    def stop(self) -> None:
        """Take the server down and end the motion thread."""
        self.take_down()
        self._quit.set()
        self._wake.set()
        if self._motion_thread is not None:
            self._motion_thread.join(2.0)
        self._join_finished(timeout=2.0)

    def _join_finished(self, *, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for t in list(self._threads):
            if t is threading.current_thread():
                continue
            t.join(max(0.0, deadline - time.monotonic()))
        self._threads = [t for t in self._threads if t.is_alive()]

    # --- state -------------------------------------------------------------------------

    @property
    def moving(self) -> bool:
        return self._motion is not None

    def flange_matrix(self) -> np.ndarray:
        """(4, 4) current flange pose (call with the cell lock held for consistency)."""
        return self._cell.world.T_base_flange.copy()

    def _freeze_motion(self) -> _Motion | None:
        """Stop the running motion at the current pose; returns it (lock held)."""
        m, self._motion = self._motion, None
        if m is not None:
            t, _ = m.at(time.monotonic())
            self._cell.world.set_flange(t)
        return m

    def teleport(self, t_base_flange: np.ndarray, *, why: str) -> None:
        """Put the flange at a pose at once (test set-up); a running motion is cancelled."""
        p = np.asarray(t_base_flange, dtype=float)[:3, 3]
        problem = reach_problem(p)
        if problem:
            raise ValueError(f"cannot teleport there: {problem}")
        with self._cell.lock:
            m = self._freeze_motion()
            self._cell.world.set_flange(t_base_flange)
        if m is not None:
            self._notify_stopped(m, f"motion cancelled: {why}")

    @staticmethod
    def _notify_stopped(m: _Motion, text: str) -> None:
        m.ok_sent.wait(2.0)  # ERR 302 must not overtake the motion's OK
        m.conn.send(rp.Error(m.id, rp.ErrorCode.STOPPED, _ascii(text)))

    # --- threads -----------------------------------------------------------------------

    def _accept_loop(self, listener: socket.socket) -> None:
        while True:
            try:
                sock, peer = listener.accept()
            except OSError:
                return  # listener closed
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            sock.settimeout(_SEND_TIMEOUT_S)  # a client that never reads cannot block us
            conn = _Connection(sock, peer, self._muted)
            with self._cell.lock:
                if self._listener is not listener:
                    conn.close()
                    return
                self._conns.add(conn)
            t = threading.Thread(target=self._serve, args=(conn,), name="sim-robot-client",
                                 daemon=True)
            t.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [t]
            log.info("robot client connected from %s:%d", *peer[:2])

    def _serve(self, conn: _Connection) -> None:
        framer = rp.LineFramer()
        try:
            while True:
                try:
                    data = conn.sock.recv(4096)
                except TimeoutError:
                    if conn.closed:
                        break
                    continue
                except OSError:
                    break
                if not data:
                    break
                for item in framer.feed(data):
                    if self._muted.is_set():
                        log.info("robot (muted): discarded %r", bytes(item)[:60]
                                 if isinstance(item, bytes) else item)
                        continue
                    if isinstance(item, rp.RobotProtocolError):
                        conn.send(rp.Error(0, rp.ErrorCode.SYNTAX, _ascii(str(item))))
                        continue
                    try:
                        self._handle(conn, item)
                    except Exception as exc:  # a bug must not kill the connection
                        log.exception("robot: internal error on %r", item)
                        conn.send(rp.Error(_salvage_id(item), rp.ErrorCode.INTERNAL,
                                           _ascii(f"internal error: {exc}")))
        finally:
            with self._cell.lock:
                self._conns.discard(conn)
            conn.close()
            log.info("robot client %s:%d disconnected", *conn.peer[:2])

    def _handle(self, conn: _Connection, line: bytes) -> None:
        try:
            req = rp.decode_request(line)
        except rp.RobotProtocolError as exc:
            code = _ERROR_CODE.get(type(exc), rp.ErrorCode.SYNTAX)
            log.warning("robot: refused line: %s", exc)
            conn.send(rp.Error(_salvage_id(line), code, _ascii(str(exc))))
            return
        if req.id in conn.used_ids:
            conn.send(rp.Error(req.id, rp.ErrorCode.DUPLICATE_ID,
                               f"id {req.id} was already used on this connection"))
            return
        conn.used_ids.add(req.id)
        if isinstance(req, rp.Ping):
            conn.send(rp.Ok(req.id))
        elif isinstance(req, rp.GetPose):
            with self._cell.lock:
                pose = matrix_to_pose(self._cell.world.T_base_flange)
            conn.send(rp.Ok(req.id, tuple(round(v, 3) + 0.0 for v in pose.as_tuple())))  # no "-0.000"
        elif isinstance(req, rp.Stop):
            with self._cell.lock:
                m = self._freeze_motion()
            if m is not None:
                self._notify_stopped(m, f"motion {m.id} stopped by STOP {req.id}")
            conn.send(rp.Ok(req.id))
        elif isinstance(req, rp.MoveL):
            self._movel(conn, req)

    def _movel(self, conn: _Connection, req: rp.MoveL) -> None:
        if req.speed > MAX_SPEED_MM_S:
            conn.send(rp.Error(req.id, rp.ErrorCode.SPEED,
                               f"speed {req.speed:g} mm/s is above {MAX_SPEED_MM_S:g} mm/s"))
            return
        target = pose_to_matrix(req.pose)
        with self._cell.lock:
            if self._motion is not None:
                busy = self._motion.id
            else:
                busy = None
                start = self._cell.world.T_base_flange.copy()
                plan = plan_linear(start, target, req.speed)
                problem = plan if isinstance(plan, str) else None
                if problem is None:
                    motion = _Motion(req.id, conn, plan, threading.Event())
                    duration = plan.duration
                    self._motion = motion
                    self._wake.set()
        if busy is None and problem is None:
            conn.send(rp.Ok(req.id))
            motion.ok_sent.set()  # the motion thread holds DONE back until OK is out
            log.info("robot: MOVEL %d to %s over %.3f s", req.id, _short(req.pose), duration)
        elif busy is not None:
            conn.send(rp.Error(req.id, rp.ErrorCode.BUSY, f"motion {busy} is still running"))
        elif problem is not None:
            conn.send(rp.Error(req.id, rp.ErrorCode.UNREACHABLE, _ascii(problem)))

    def _motion_loop(self) -> None:
        period = 1.0 / UPDATE_HZ
        while not self._quit.is_set():
            if self._motion is None:
                self._wake.wait(0.5)
                self._wake.clear()
                continue
            done = None
            with self._cell.lock:
                m = self._motion
                if m is not None:
                    t, finished = m.at(time.monotonic())
                    self._cell.world.set_flange(t)
                    if finished:
                        self._motion = None
                        done = m
            if done is not None:
                done.ok_sent.wait(2.0)
                done.conn.send(rp.Done(done.id))
                log.info("robot: DONE %d", done.id)
                continue
            self._quit.wait(period)


def _short(pose: Pose) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in pose.as_tuple()) + ")"
