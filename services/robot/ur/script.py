"""URScript for the secondary client interface (TCP port 30002), and UR poses: a pure codec.

Poses. Gripsight's pose is ``(x, y, z)`` mm and ``(rx, ry, rz)`` degrees with
``R = Rx(rx) Ry(ry) Rz(rz)`` (:mod:`services.geometry`); a UR pose ``p[x, y, z, rx, ry,
rz]`` is metres and a rotation vector (axis times angle, radians), both in the robot's
base frame. The frame is the same; only units and the rotation's parametrisation change.
A rotation vector is not unique at 180 degrees (``v`` and ``-v`` are the same rotation):
:func:`rotation_vector` returns the one with a non-negative first non-zero component
there, and every consumer compares rotations as matrices.

Programs. The link sends one small program per command (a new program replaces the
running one on the controller)::

    def gripsight_move_12():
      set_tcp(p[0, 0, 0, 0, 0, 0])
      write_output_integer_register(24, 12)
      movel(p[0.450000, 0.000000, 0.400000, 3.141593, 0.000000, 0.000000], a=1.2, v=0.15)
      write_output_integer_register(25, 12)
    end

Register 24 says which motion started, 25 which finished; RTDE reports both
(``output_int_register_24/25``), so the link judges a motion from what the controller did,
not from a timer. :func:`parse_program` reads the same subset back (the simulated
controller runs it) and raises :class:`ScriptError` for anything else, with the line.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from services.geometry import Pose, matrix_to_pose, pose_to_matrix

__all__ = [
    "STARTED_REGISTER", "DONE_REGISTER", "ScriptError", "rotation_vector", "rotation_matrix",
    "pose_to_ur", "ur_to_pose", "movel_program", "stop_program", "tcp_program",
    "Statement", "Program", "parse_program",
]

STARTED_REGISTER = 24  # output_int_register_24: the id of the motion that started
DONE_REGISTER = 25     # output_int_register_25: the id of the motion that finished
_NEAR_PI = 1e-6


class ScriptError(ValueError):
    """A program outside the subset, or values that cannot be sent; names what arrived."""


# --- rotations ----------------------------------------------------------------------------

def rotation_vector(r: np.ndarray) -> np.ndarray:
    """(3,) rotation vector (axis * angle, radians, angle in [0, pi]) of a (3, 3) rotation.

    Near pi the axis is taken from the symmetric part, ``sym(R) = cos I + (1 - cos) n n^T``
    (the sine-based formula divides by ~0 there), signed by the antisymmetric part; at pi
    itself (no sign left) so that its largest component is positive.
    """
    r = np.asarray(r, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"expected a finite (3, 3) rotation, got shape {r.shape}")
    cos = float(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))
    angle = math.acos(cos)
    if angle < 1e-12:
        return np.zeros(3)
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if math.pi - angle > 1e-4:
        return w / (2.0 * math.sin(angle)) * angle
    # near pi: sym(R) = cos I + (1 - cos) n n^T, so n n^T = (sym(R) - cos I) / (1 - cos);
    # take the column of the largest diagonal, signed by the antisymmetric part
    b = ((r + r.T) / 2.0 - cos * np.eye(3)) / (1.0 - cos)
    k = int(np.argmax(np.diag(b)))
    n = b[:, k] / math.sqrt(max(b[k, k], 1e-300))
    n /= np.linalg.norm(n)
    if np.linalg.norm(w) < _NEAR_PI:  # at pi itself: a fixed choice of sign
        n = n * (1.0 if n[int(np.argmax(np.abs(n)))] > 0 else -1.0)
    elif np.dot(n, w) < 0:  # w = 2 sin(angle) n
        n = -n
    return n * angle


def rotation_matrix(v) -> np.ndarray:
    """(3, 3) rotation of a rotation vector (Rodrigues' formula)."""
    v = np.asarray(v, dtype=float).ravel()
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"a rotation vector has 3 finite values, got {v!r}")
    angle = float(np.linalg.norm(v))
    if angle < 1e-12:
        return np.eye(3)
    k = v / angle
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * kx + (1.0 - math.cos(angle)) * (kx @ kx)


def pose_to_ur(pose: Pose) -> tuple[float, float, float, float, float, float]:
    """Gripsight pose (mm, deg, Rx Ry Rz) -> UR pose (m, rotation vector rad)."""
    t = pose_to_matrix(pose)
    v = rotation_vector(t[:3, :3])
    return (t[0, 3] / 1000.0, t[1, 3] / 1000.0, t[2, 3] / 1000.0,
            float(v[0]), float(v[1]), float(v[2]))


def ur_to_pose(values) -> Pose:
    """UR pose (m, rotation vector rad) -> Gripsight pose (mm, deg, Rx Ry Rz)."""
    vals = [float(v) for v in values]
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"a UR pose has 6 finite values, got {values!r}")
    t = np.eye(4)
    t[:3, :3] = rotation_matrix(vals[3:])
    t[:3, 3] = np.array(vals[:3]) * 1000.0
    return matrix_to_pose(t)


# --- programs the link sends --------------------------------------------------------------

def _p(values) -> str:
    vals = [float(v) for v in values]
    if len(vals) != 6 or not all(math.isfinite(v) for v in vals):
        raise ScriptError(f"a pose has 6 finite values, got {values!r}")
    return "p[" + ", ".join(f"{v:.6f}" for v in vals) + "]"


def _ident(cid: int) -> int:
    if not isinstance(cid, int) or isinstance(cid, bool) or not 1 <= cid <= 2**31 - 1:
        raise ScriptError(f"a command id is 1..2**31-1, got {cid!r}")
    return cid


def movel_program(cid: int, pose: Pose, speed_mm_s: float, *, accel_mm_s2: float = 1200.0) -> bytes:
    """The program of motion ``cid``: flange TCP, mark started, movel, mark done."""
    cid = _ident(cid)
    v, a = float(speed_mm_s) / 1000.0, float(accel_mm_s2) / 1000.0
    if not (math.isfinite(v) and v > 0 and math.isfinite(a) and a > 0):
        raise ScriptError(f"speed and acceleration must be positive, got {speed_mm_s!r}, "
                          f"{accel_mm_s2!r}")
    return (f"def gripsight_move_{cid}():\n"
            f"  set_tcp(p[0, 0, 0, 0, 0, 0])\n"
            f"  write_output_integer_register({STARTED_REGISTER}, {cid})\n"
            f"  movel({_p(pose_to_ur(pose))}, a={a:.4f}, v={v:.4f})\n"
            f"  write_output_integer_register({DONE_REGISTER}, {cid})\n"
            f"end\n").encode("ascii")


def stop_program(cid: int, *, decel_mm_s2: float = 2000.0) -> bytes:
    """Stop at once: a program that only decelerates (it replaces the running motion)."""
    cid = _ident(cid)
    return (f"def gripsight_stop_{cid}():\n"
            f"  stopl({float(decel_mm_s2) / 1000.0:.4f})\n"
            f"end\n").encode("ascii")


def tcp_program() -> bytes:
    """Make the controller's TCP the flange, so every pose read and sent is the flange's."""
    return (b"def gripsight_flange_tcp():\n"
            b"  set_tcp(p[0, 0, 0, 0, 0, 0])\n"
            b"  textmsg(\"gripsight: TCP set to the flange\")\n"
            b"end\n")


# --- the subset, parsed (the simulated controller runs it) --------------------------------

@dataclass(frozen=True)
class Statement:
    """One call: ``name`` and its arguments (floats, 6-tuples for poses, a str)."""

    line: int
    name: str
    args: tuple
    kwargs: tuple[tuple[str, float], ...] = ()

    def kw(self, key: str, default: float) -> float:
        return dict(self.kwargs).get(key, default)


@dataclass(frozen=True)
class Program:
    name: str
    body: tuple[Statement, ...]


_DEF = re.compile(r"(def|sec)\s+([A-Za-z_][A-Za-z0-9_]*)\s*\(\s*\)\s*:\s*$")
_CALL = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\s*\((.*)\)\s*$")
_NUM = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_POSE = re.compile(r"p\[\s*(" + _NUM + r"(?:\s*,\s*" + _NUM + r"){5})\s*\]")
_KNOWN = {"movel": (1, {"a", "v", "t", "r"}), "movej": (1, {"a", "v", "t", "r"}),
          "stopl": (1, set()), "stopj": (1, set()), "set_tcp": (1, set()),
          "textmsg": (1, set()), "sleep": (1, set()),
          "write_output_integer_register": (2, set())}


def _arg(text: str, line: int):
    text = text.strip()
    if m := _POSE.fullmatch(text):
        return tuple(float(v) for v in m.group(1).split(","))
    if re.fullmatch(_NUM, text):
        return float(text)
    if len(text) >= 2 and text[0] == text[-1] == '"' and '"' not in text[1:-1]:
        return text[1:-1]
    raise ScriptError(f"line {line}: {text[:60]!r} is not a number, a pose p[...] or a string")


def _split_args(text: str) -> list[str]:
    out, depth, cur, quoted = [], 0, "", False
    for c in text:
        if c == '"':
            quoted = not quoted
        elif not quoted and c == "[":
            depth += 1
        elif not quoted and c == "]":
            depth -= 1
        if c == "," and depth == 0 and not quoted:
            out.append(cur)
            cur = ""
        else:
            cur += c
    if cur.strip():
        out.append(cur)
    return out


def _statement(text: str, line: int) -> Statement:
    m = _CALL.fullmatch(text)
    if not m:
        raise ScriptError(f"line {line}: {text[:60]!r} is not a call")
    name = m.group(1)
    if name not in _KNOWN:
        raise ScriptError(f"line {line}: {name}() is not in the URScript subset this "
                          f"controller runs ({', '.join(sorted(_KNOWN))})")
    n_args, kw_names = _KNOWN[name]
    args, kwargs = [], []
    for part in _split_args(m.group(2)):
        key, eq, value = part.partition("=")
        if eq and key.strip().isidentifier():
            if key.strip() not in kw_names:
                raise ScriptError(f"line {line}: {name}() takes no argument {key.strip()!r}")
            v = _arg(value, line)
            if not isinstance(v, float) or not math.isfinite(v):
                raise ScriptError(f"line {line}: {key.strip()}= must be a number")
            kwargs.append((key.strip(), v))
        else:
            args.append(_arg(part, line))
    if len(args) != n_args:
        raise ScriptError(f"line {line}: {name}() takes {n_args} positional argument(s), "
                          f"got {len(args)}")
    pose_arg = name in ("movel", "movej", "set_tcp")
    if pose_arg and not (isinstance(args[0], tuple) and all(map(math.isfinite, args[0]))):
        raise ScriptError(f"line {line}: {name}() needs a finite pose p[x, y, z, rx, ry, rz]")
    if name in ("stopl", "stopj", "sleep") and not (isinstance(args[0], float)
                                                      and math.isfinite(args[0]) and args[0] >= 0):
        raise ScriptError(f"line {line}: {name}() needs a number >= 0")
    if name == "write_output_integer_register" and not all(
            isinstance(a, float) and a.is_integer() for a in args):
        raise ScriptError(f"line {line}: {name}() takes two integers")
    return Statement(line, name, tuple(args), tuple(kwargs))


def parse_program(text: str) -> Program:
    """A ``def name():`` ... ``end`` program of the subset; :class:`ScriptError` else."""
    lines = [(i + 1, ln.split("#", 1)[0].strip()) for i, ln in enumerate(text.splitlines())]
    lines = [(i, ln) for i, ln in lines if ln]
    if not lines:
        raise ScriptError("empty program")
    first_no, first = lines[0]
    m = _DEF.fullmatch(first)
    if not m:
        raise ScriptError(f"line {first_no}: a program starts with 'def name():', got "
                          f"{first[:60]!r}")
    if lines[-1][1] != "end" or len(lines) < 2:
        raise ScriptError(f"program {m.group(2)} does not end with 'end'")
    body = tuple(_statement(ln, i) for i, ln in lines[1:-1])
    return Program(m.group(2), body)
