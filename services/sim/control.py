"""The control / ground-truth port: JSON lines over TCP, for tests and benchmarks only.

The console's vision never uses it. One JSON object per line in, one JSON object per
line out; every reply has ``"ok"``; failures are ``{"ok": false, "error": "..."}`` and
the connection stays open. The command reference is ``docs/sim.md``.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import threading

from services.geometry import Pose

__all__ = ["ControlServer", "COMMANDS", "MAX_LINE"]

log = logging.getLogger("gripsight.sim.control")

MAX_LINE = 65536


class _Refused(ValueError):
    pass


def _num(req: dict, key: str, *, default=None, required: bool = True) -> float | None:
    if key not in req:
        if required:
            raise _Refused(f"missing {key!r}")
        return default
    v = req[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _Refused(f"{key!r} must be a finite number, got {v!r}")
    return float(v)


def _int(req: dict, key: str, *, default=None) -> int:
    v = req.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise _Refused(f"{key!r} must be an integer, got {v!r}")
    return v


def _str(req: dict, key: str) -> str:
    v = req.get(key)
    if not isinstance(v, str):
        raise _Refused(f"{key!r} must be a string, got {v!r}")
    return v


def _flag(req: dict, key: str) -> bool:
    v = req.get(key)
    if not isinstance(v, bool):
        raise _Refused(f"{key!r} must be true or false, got {v!r}")
    return v


def _truth(cell, req):
    return cell.truth()


def _scene(cell, req):
    seed = _int(req, "seed")
    if seed < 0:
        raise _Refused(f"'seed' must be >= 0, got {seed}")
    layout = req.get("layout", "paper")
    if not isinstance(layout, str):
        raise _Refused(f"'layout' must be a string, got {layout!r}")
    plain = _flag(req, "plain_blocks") if "plain_blocks" in req else None
    cell.new_scene(seed, n_distractors=_int(req, "n_distractors", default=3), layout=layout,
                   plain_blocks=plain)
    return {}


_LIGHT_NUMBERS = ("exposure", "light_k", "white_balance_k", "awb_drift", "awb_period_s")


def _light(cell, req):
    """Change the light: any of exposure, light_k, white_balance_k (null = balanced for
    the light), gains ([B, G, R] or null), awb_drift, awb_period_s; none = just report."""
    unknown = sorted(set(req) - set(_LIGHT_NUMBERS) - {"cmd", "gains"})
    if unknown:
        raise _Refused(f"unknown light settings {unknown}; known: "
                       f"{sorted(_LIGHT_NUMBERS + ('gains',))}")
    changes = {}
    for key in _LIGHT_NUMBERS:
        if key in req:
            if key == "white_balance_k" and req[key] is None:
                changes[key] = None
            else:
                changes[key] = _num(req, key)
    if "gains" in req:
        g = req["gains"]
        if g is not None and (not isinstance(g, list) or len(g) != 3):
            raise _Refused(f"'gains' must be [B, G, R] or null, got {g!r}")
        changes["gains"] = None if g is None else [_num({"v": v}, "v") for v in g]
    light = cell.set_light(**changes) if changes else cell.light
    return {"light": light.to_dict(), "channel_gains_bgr":
            [round(float(v), 4) for v in cell.light_gains()]}


def _place(cell, req):
    cell.place(_str(req, "name"), _num(req, "x"), _num(req, "y"),
               _num(req, "yaw_deg", required=False))
    return {}


def _remove(cell, req):
    cell.remove(_str(req, "name"))
    return {}


def _mode(cell, req):
    cell.set_mode(_str(req, "mode"))
    return {}


def _home(cell, req):
    cell.home()
    return {}


def _teleport(cell, req):
    pose = req.get("pose")
    if not isinstance(pose, list) or len(pose) != 6:
        raise _Refused(f"'pose' must be a list [x, y, z, rx, ry, rz], got {pose!r}")
    vals = [_num({"v": v}, "v") for v in pose]
    cell.teleport(Pose(*vals))
    return {}


def _robot_server(cell, req):
    cell.set_robot_server(_flag(req, "up"))
    return {"up": cell.robot.up, "port": cell.robot.port}


def _robot_mute(cell, req):
    cell.robot.set_muted(_flag(req, "mute"))
    return {"muted": cell.robot.muted}


def _gripper_inject(cell, req):
    text = _str(req, "hex")
    try:
        data = bytes.fromhex(text)
    except ValueError:
        raise _Refused(f"'hex' is not hexadecimal bytes: {text[:40]!r}") from None
    to = req.get("to", "host")
    if to == "host":
        cell.gripper.inject_to_host(data)
    elif to == "gripper":
        cell.gripper.inject_to_gripper(data)
    else:
        raise _Refused(f"'to' must be 'host' or 'gripper', got {to!r}")
    return {"bytes": len(data)}


def _gripper_mute(cell, req):
    cell.gripper.set_muted(_flag(req, "mute"))
    return {"muted": cell.gripper.muted}


def _gripper_fault(cell, req):
    with cell.lock:
        if "during" in req:  # a fault armed for a later moment: the kinds that have one
            if not hasattr(cell.gripper, "corrupt_replies"):
                raise _Refused(f"the {cell.gripper_kind} gripper has no armed faults "
                               "('during')")
            cell.gripper.set_fault(_int(req, "fault"), during=_str(req, "during"))
        else:
            cell.gripper.set_fault(_int(req, "fault"))
        return {"gripper": cell.gripper.status()}


def _gripper_corrupt(cell, req):
    if not hasattr(cell.gripper, "corrupt_replies"):
        raise _Refused(f"the {cell.gripper_kind} gripper cannot corrupt its replies' CRC "
                       "(use gripper_inject)")
    with cell.lock:
        cell.gripper.corrupt_replies(_int(req, "replies"))
    return {}


def _gripper_hang_up(cell, req):
    cell.gripper.hang_up(_num(req, "seconds"))
    return {"port": cell.gripper.port}
def _ur(cell):
    if getattr(cell, "robot_kind", "line") != "ur":
        raise _Refused("the simulated robot is not a Universal Robots controller "
                       "(start the cell with --robot ur)")
    return cell.robot


def _ur_fault(cell, req):
    return {"ur": _ur(cell).fault(_str(req, "fault"))}


def _ur_state(cell, req):
    ur = _ur(cell)
    power = _str(req, "power") if "power" in req else None
    remote = _flag(req, "remote") if "remote" in req else None
    lock_s = _num(req, "protective_lock_s", required=False)
    if lock_s is not None and lock_s < 0:
        raise _Refused(f"'protective_lock_s' must be >= 0, got {lock_s}")
    return {"ur": ur.set_state(power=power, remote=remote, protective_lock_s=lock_s)}


def _ur_reset(cell, req):
    return {"ur": _ur(cell).reset()}


def _ur_drop_rtde(cell, req):
    return {"dropped": _ur(cell).drop_rtde()}


def _ur_inject_rtde(cell, req):
    text = _str(req, "hex")
    try:
        data = bytes.fromhex(text)
    except ValueError:
        raise _Refused(f"'hex' is not hexadecimal bytes: {text[:40]!r}") from None
    return {"clients": _ur(cell).inject_rtde(data), "bytes": len(data)}


def _stats(cell, req):
    return cell.stats()


def _ping(cell, req):
    return {}


COMMANDS = {
    "ping": _ping, "truth": _truth, "light": _light, "stats": _stats, "scene": _scene, "place": _place,
    "remove": _remove, "mode": _mode, "home": _home, "teleport": _teleport,
    "robot_server": _robot_server, "robot_mute": _robot_mute, "gripper_inject": _gripper_inject,
    "gripper_fault": _gripper_fault, "gripper_mute": _gripper_mute,
    "gripper_corrupt": _gripper_corrupt, "gripper_hang_up": _gripper_hang_up,
    "ur_reset": _ur_reset, "ur_fault": _ur_fault, "ur_state": _ur_state,
    "ur_drop_rtde": _ur_drop_rtde, "ur_inject_rtde": _ur_inject_rtde,
}


def handle_line(cell, line: bytes) -> dict:
    """Execute one request line; always returns a reply dict (never raises)."""
    try:
        req = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        return {"ok": False, "error": f"not a JSON line ({exc}): {line[:80]!r}"}
    if not isinstance(req, dict) or not isinstance(req.get("cmd"), str):
        return {"ok": False, "error": f"expected an object with a 'cmd' string, got {str(req)[:80]}"}
    fn = COMMANDS.get(req["cmd"])
    if fn is None:
        return {"ok": False, "error": f"unknown cmd {req['cmd']!r}; known: {sorted(COMMANDS)}"}
    try:
        out = fn(cell, req)
    except (_Refused, ValueError, KeyError) as exc:  # WorldError, CellError are ValueErrors
        return {"ok": False, "error": f"{req['cmd']}: {exc}"}
    except Exception as exc:
        log.exception("control: %s failed", req["cmd"])
        return {"ok": False, "error": f"{req['cmd']}: internal error: {exc}"}
    reply = {"ok": True}
    reply.update(out)
    return reply


class ControlServer:
    """JSON-lines TCP server on ``host:port`` (0 = ephemeral)."""

    def __init__(self, cell, *, host: str = "127.0.0.1", port: int = 0) -> None:
        self._cell = cell
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, int(port)))
        self._sock.listen(8)
        self.host, self.port = self._sock.getsockname()[:2]
        self._conns: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []

    def start(self) -> None:
        t = threading.Thread(target=self._accept_loop, name="sim-control-accept", daemon=True)
        t.start()
        self._threads.append(t)
        log.info("control port on %s:%d", self.host, self.port)

    def stop(self) -> None:
        try:
            self._sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        self._sock.close()
        with self._lock:
            conns = list(self._conns)
        for c in conns:
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            c.close()
        for t in self._threads:
            t.join(2.0)

    def _accept_loop(self) -> None:
        while True:
            try:
                conn, _ = self._sock.accept()
            except OSError:
                return
            with self._lock:
                self._conns.add(conn)
            t = threading.Thread(target=self._serve, args=(conn,), name="sim-control-client",
                                 daemon=True)
            t.start()
            self._threads = [x for x in self._threads if x.is_alive()] + [t]

    def _serve(self, conn: socket.socket) -> None:
        buf = bytearray()
        try:
            while True:
                try:
                    data = conn.recv(65536)
                except OSError:
                    return
                if not data:
                    return
                buf.extend(data)
                while True:
                    nl = buf.find(b"\n")
                    if nl < 0:
                        if len(buf) > MAX_LINE:
                            buf.clear()
                            self._reply(conn, {"ok": False,
                                               "error": f"line longer than {MAX_LINE} bytes"})
                        break
                    line = bytes(buf[:nl]).strip()
                    del buf[: nl + 1]
                    if line:
                        self._reply(conn, handle_line(self._cell, line))
        finally:
            with self._lock:
                self._conns.discard(conn)
            conn.close()

    @staticmethod
    def _reply(conn: socket.socket, reply: dict) -> None:
        try:
            conn.sendall(json.dumps(reply).encode("utf-8") + b"\n")
        except OSError:
            pass
