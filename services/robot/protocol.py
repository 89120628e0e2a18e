"""Robot controller protocol: line-based ASCII over TCP (see ``docs/protocols.md``).

Pure functions over bytes; no sockets here. Every malformed input raises a
:class:`RobotProtocolError` subclass that carries the offending line.

Requests (console -> controller), one per line, ``<id>`` a decimal integer in
``1 .. 2**31 - 1`` chosen by the client::

    <id> MOVEL <x> <y> <z> <rx> <ry> <rz> <speed>   linear move, mm / deg / mm/s
    <id> POSE                                          read the flange pose
    <id> STOP                                          stop at once, cancel the motion
    <id> PING                                          liveness check

Replies and events (controller -> console)::

    OK <id> [<value> ...]          accepted (MOVEL: motion started; POSE: 6 values)
    DONE <id>                      asynchronous: motion <id> has finished
    ERR <id> <code> <text>         refused or failed, ``<code>`` from :class:`ErrorCode`
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import IntEnum

from services.geometry import Pose

__all__ = [
    "MAX_LINE",
    "MAX_ID",
    "ErrorCode",
    "RobotProtocolError",
    "MalformedLine",
    "UnknownCommand",
    "BadArgument",
    "LineTooLong",
    "MoveL",
    "GetPose",
    "Stop",
    "Ping",
    "Ok",
    "Done",
    "Error",
    "Request",
    "Reply",
    "encode_request",
    "decode_request",
    "encode_reply",
    "decode_reply",
    "LineFramer",
]

MAX_LINE = 256
MAX_ID = 2**31 - 1
# A protocol number: optional sign, decimal digits with an optional point, optional
# exponent. Python's float() also takes '1_0', 'inf', ' 1', which the wire does not.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


class ErrorCode(IntEnum):
    """Numeric error codes of ``ERR`` replies."""

    SYNTAX = 100          # the line could not be parsed
    UNKNOWN_COMMAND = 101
    BAD_ARGUMENT = 102    # wrong count, not a number, not finite
    DUPLICATE_ID = 103    # this id was already used on this connection
    UNREACHABLE = 201     # target outside the reachable workspace
    SPEED = 202           # speed outside (0, max]
    BUSY = 301            # a motion is already running
    STOPPED = 302         # the motion was cancelled by STOP
    INTERNAL = 500


class RobotProtocolError(ValueError):
    """A line that is not valid protocol. ``line`` holds what arrived."""

    def __init__(self, message: str, line: bytes = b"") -> None:
        shown = line[:80].decode("ascii", "backslashreplace")
        super().__init__(f"{message}: {shown!r}" if line else message)
        self.line = line


class MalformedLine(RobotProtocolError):
    pass


class UnknownCommand(RobotProtocolError):
    pass


class BadArgument(RobotProtocolError):
    pass


class LineTooLong(RobotProtocolError):
    pass


# --- requests -----------------------------------------------------------------------------

@dataclass(frozen=True)
class MoveL:
    id: int
    pose: Pose
    speed: float  # mm/s


@dataclass(frozen=True)
class GetPose:
    id: int


@dataclass(frozen=True)
class Stop:
    id: int


@dataclass(frozen=True)
class Ping:
    id: int


Request = MoveL | GetPose | Stop | Ping

# --- replies ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ok:
    id: int
    values: tuple[float, ...] = ()


@dataclass(frozen=True)
class Done:
    id: int


@dataclass(frozen=True)
class Error:
    id: int
    code: int
    text: str


Reply = Ok | Done | Error


def _fmt(v: float) -> str:
    return f"{v:.3f}"


def _check_id(i: int) -> int:
    if not isinstance(i, int) or isinstance(i, bool) or not 0 <= i <= MAX_ID:
        raise BadArgument(f"id must be an integer in 0..{MAX_ID}, got {i!r}")
    return i


def _check_text(text: str) -> str:
    if not isinstance(text, str) or not text.isascii() or any(ord(c) < 32 for c in text):
        raise BadArgument(f"error text must be one line of printable ASCII, got {text!r}")
    return text


def _line(text: str) -> bytes:
    out = text.encode("ascii")
    if len(out) - 1 > MAX_LINE:
        raise BadArgument(f"encoded line is {len(out) - 1} bytes, longer than {MAX_LINE}: "
                          f"{out[:60]!r}...")
    return out


def encode_request(req: Request) -> bytes:
    """Encode a request as one ``\\n``-terminated ASCII line."""
    if not isinstance(req, (MoveL, GetPose, Stop, Ping)):
        raise TypeError(f"not a robot request: {req!r}")
    rid = _check_id(req.id)
    if rid == 0:
        raise BadArgument("request id 0 is reserved for controller-side errors")
    if isinstance(req, MoveL):
        vals = (*req.pose.as_tuple(), float(req.speed))
        if not all(math.isfinite(v) for v in vals):
            raise BadArgument(f"MOVEL values must be finite, got {vals}")
        if req.speed <= 0:
            raise BadArgument(f"speed must be positive, got {req.speed}")
        body = " ".join(_fmt(v) for v in vals)
        return _line(f"{rid} MOVEL {body}\n")
    if isinstance(req, GetPose):
        return f"{rid} POSE\n".encode("ascii")
    if isinstance(req, Stop):
        return f"{rid} STOP\n".encode("ascii")
    if isinstance(req, Ping):
        return f"{rid} PING\n".encode("ascii")
    raise TypeError(f"not a robot request: {req!r}")


def _split(line: bytes) -> list[str]:
    if len(line.rstrip(b"\r\n")) > MAX_LINE:
        raise LineTooLong(f"line longer than {MAX_LINE} bytes", line)
    try:
        text = line.decode("ascii")
    except UnicodeDecodeError:
        raise MalformedLine("line is not ASCII", line) from None
    text = text.rstrip("\r\n")
    if any(ord(c) < 32 and c != "\t" for c in text):
        raise MalformedLine("line holds control characters", line)
    parts = text.split()
    if not parts:
        raise MalformedLine("empty line", line)
    return parts


def _parse_id(tok: str, line: bytes) -> int:
    if not tok.isdigit():
        raise MalformedLine(f"id must be a decimal integer, got {tok!r}", line)
    val = int(tok)
    if val > MAX_ID:
        raise MalformedLine(f"id {val} exceeds {MAX_ID}", line)
    return val


def _parse_floats(toks: list[str], n: int, what: str, line: bytes) -> list[float]:
    if len(toks) != n:
        raise BadArgument(f"{what} takes {n} numbers, got {len(toks)}", line)
    out = []
    for t in toks:
        if not _NUMBER.fullmatch(t):
            raise BadArgument(f"{what}: {t!r} is not a number", line)
        v = float(t)
        if not math.isfinite(v):
            raise BadArgument(f"{what}: {t!r} is not finite", line)
        out.append(v)
    return out


def decode_request(line: bytes) -> Request:
    """Parse one request line (with or without its terminator)."""
    parts = _split(line)
    if len(parts) < 2:
        raise MalformedLine("a request is '<id> <COMMAND> [args]'", line)
    rid = _parse_id(parts[0], line)
    if rid == 0:
        raise BadArgument("request id 0 is reserved", line)
    cmd, args = parts[1].upper(), parts[2:]
    if cmd == "MOVEL":
        vals = _parse_floats(args, 7, "MOVEL", line)
        if vals[6] <= 0:
            raise BadArgument(f"MOVEL speed must be positive, got {vals[6]}", line)
        return MoveL(rid, Pose(*vals[:6]), vals[6])
    if cmd in ("POSE", "STOP", "PING"):
        if args:
            raise BadArgument(f"{cmd} takes no arguments, got {len(args)}", line)
        return {"POSE": GetPose, "STOP": Stop, "PING": Ping}[cmd](rid)
    raise UnknownCommand(f"unknown command {parts[1]!r}", line)


def encode_reply(rep: Reply) -> bytes:
    """Encode a reply or event as one ``\\n``-terminated ASCII line."""
    if not isinstance(rep, (Ok, Done, Error)):
        raise TypeError(f"not a robot reply: {rep!r}")
    rid = _check_id(rep.id)
    if isinstance(rep, Ok):
        if not all(math.isfinite(v) for v in rep.values):
            raise BadArgument(f"OK values must be finite, got {rep.values}")
        tail = "".join(" " + _fmt(v) for v in rep.values)
        return _line(f"OK {rid}{tail}\n")
    if isinstance(rep, Done):
        return f"DONE {rid}\n".encode("ascii")
    if isinstance(rep, Error):
        if not 0 <= int(rep.code) <= 999:
            raise BadArgument(f"error code must be 0..999, got {rep.code}")
        return _line(f"ERR {rid} {int(rep.code)} {_check_text(rep.text)}".rstrip() + "\n")
    raise TypeError(f"not a robot reply: {rep!r}")


def decode_reply(line: bytes) -> Reply:
    """Parse one reply or event line from the controller."""
    parts = _split(line)
    kind = parts[0].upper()
    if kind not in ("OK", "DONE", "ERR"):
        raise UnknownCommand(f"unknown reply {parts[0]!r}", line)
    if len(parts) < 2:
        raise MalformedLine(f"{kind} needs an id", line)
    rid = _parse_id(parts[1], line)
    if kind == "OK":
        args = parts[2:]
        return Ok(rid, tuple(_parse_floats(args, len(args), "OK", line)))
    if kind == "DONE":
        if len(parts) != 2:
            raise MalformedLine("DONE takes only an id", line)
        return Done(rid)
    if len(parts) < 3 or not parts[2].isdigit() or len(parts[2]) > 3:
        raise MalformedLine("ERR is 'ERR <id> <code> <text>'", line)
    text = line.decode("ascii").rstrip("\r\n").split(None, 3)
    return Error(rid, int(parts[2]), text[3] if len(text) > 3 else "")


class LineFramer:
    """Splits a byte stream into lines; an over-long line is reported, then skipped.

    ``feed`` returns a list whose items are complete lines (bytes, without the
    terminator) or :class:`LineTooLong` errors, in arrival order, so the caller can
    log each error and carry on with the next line.
    """

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self._buf = bytearray()
        self._max = max_line
        self._discarding = False

    def feed(self, data: bytes) -> list[bytes | RobotProtocolError]:
        out: list[bytes | RobotProtocolError] = []
        self._buf.extend(data)
        while True:
            nl = self._buf.find(b"\n")
            if nl < 0:
                # max + 1: a full-length line's CR may arrive in a chunk before its LF
                if len(self._buf) > self._max + 1:
                    if not self._discarding:
                        out.append(LineTooLong(f"line longer than {self._max} bytes",
                                               bytes(self._buf[:80])))
                    self._discarding = True
                    self._buf.clear()
                return out
            line = bytes(self._buf[:nl])
            if line.endswith(b"\r"):
                line = line[:-1]
            del self._buf[: nl + 1]
            if self._discarding:
                self._discarding = False
                continue
            if len(line) > self._max:
                out.append(LineTooLong(f"line longer than {self._max} bytes", line[:80]))
                continue
            if line.strip():
                out.append(line)

    def clear(self) -> None:
        self._buf.clear()
        self._discarding = False
