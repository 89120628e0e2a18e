"""The Dashboard server (TCP port 29999): one command line in, one reply line out. Pure.

Written from Universal Robots' Dashboard server manual. The server greets every
connection with a welcome line; a command is ASCII ending in ``\\n``; the reply is one
line. A command that worked answers with a fixed text (``Powering on``, ``Brake
releasing``, ...); anything else is the controller's refusal, which the console quotes.

>>> parse_reply("robot_mode", b"Robotmode: RUNNING\\n")
DashboardReply(action='robot_mode', ok=True, value='RUNNING', text='Robotmode: RUNNING')
>>> parse_reply("unlock_protective_stop", b"Cannot unlock protective stop until 5s after occurrence")
... # doctest: +NORMALIZE_WHITESPACE
DashboardReply(action='unlock_protective_stop', ok=False, value='',
               text='Cannot unlock protective stop until 5s after occurrence')
"""

from __future__ import annotations

from dataclasses import dataclass

from services.robot.ur.rtde import ROBOT_MODES, SAFETY_MODES

__all__ = ["WELCOME", "MAX_LINE", "COMMANDS", "DashboardError", "DashboardReply",
           "encode_command", "parse_reply", "LineSplitter"]

WELCOME = "Connected: Universal Robots Dashboard Server"
MAX_LINE = 1024

#: action -> (command line, what a success starts with; None: a value reply).
COMMANDS: dict[str, tuple[str, str | None]] = {
    "power_on": ("power on", "Powering on"),
    "power_off": ("power off", "Powering off"),
    "brake_release": ("brake release", "Brake releasing"),
    "unlock_protective_stop": ("unlock protective stop", "Protective stop releasing"),
    "close_safety_popup": ("close safety popup", "closing safety popup"),
    "close_popup": ("close popup", "closing popup"),
    "stop": ("stop", "Stopped"),
    "robot_mode": ("robotmode", None),
    "safety_status": ("safetystatus", None),
    "safety_mode": ("safetymode", None),
    "remote_control": ("is in remote control", None),
    "polyscope_version": ("PolyscopeVersion", None),
}
_VALUE_PREFIX = {"robot_mode": "Robotmode:", "safety_status": "Safetystatus:",
                 "safety_mode": "Safetymode:"}
_NAMES = {"robot_mode": set(ROBOT_MODES.values()),
          "safety_status": set(SAFETY_MODES.values()),
          "safety_mode": set(SAFETY_MODES.values())}


class DashboardError(ValueError):
    """A reply that is no Dashboard line at all (not text, too long)."""


@dataclass(frozen=True)
class DashboardReply:
    """``ok`` when the reply is the documented success; ``value`` for the queries;
    ``text`` the reply as the controller wrote it (quoted in the log on refusal)."""

    action: str
    ok: bool
    value: str
    text: str


def encode_command(action: str) -> bytes:
    try:
        line, _ = COMMANDS[action]
    except KeyError:
        raise ValueError(f"no Dashboard action {action!r} (actions: {', '.join(COMMANDS)})") \
            from None
    return line.encode("ascii") + b"\n"


def _text(line: bytes) -> str:
    if len(line) > MAX_LINE:
        raise DashboardError(f"reply of {len(line)} bytes, longer than {MAX_LINE}: {line[:60]!r}")
    try:
        text = line.decode("utf-8").strip("\r\n")
    except UnicodeDecodeError:
        raise DashboardError(f"reply is not text: {line[:60]!r}") from None
    if any(ord(c) < 32 and c != "\t" for c in text):
        raise DashboardError(f"reply holds control characters: {line[:60]!r}")
    return text


def parse_reply(action: str, line: bytes) -> DashboardReply:
    """Judge the reply to ``action``; raises :class:`DashboardError` only for non-text."""
    if action not in COMMANDS:
        raise ValueError(f"no Dashboard action {action!r}")
    text = _text(line)
    _, success = COMMANDS[action]
    if success is not None:
        return DashboardReply(action, text.lower().startswith(success.lower()), "", text)
    if action in _VALUE_PREFIX:
        prefix = _VALUE_PREFIX[action]
        if text.startswith(prefix):
            value = text[len(prefix):].strip()
            if value in _NAMES[action]:
                return DashboardReply(action, True, value, text)
        return DashboardReply(action, False, "", text)
    if action == "remote_control":
        v = text.strip().lower()
        return DashboardReply(action, v in ("true", "false"), v if v in ("true", "false") else "",
                              text)
    # polyscope_version
    ok = text.startswith("URSoftware")
    return DashboardReply(action, ok, text.split()[1] if ok and len(text.split()) > 1 else "",
                          text)


class LineSplitter:
    """Lines of a byte stream (without ``\\n``); an over-long line is an error item."""

    def __init__(self, max_line: int = MAX_LINE) -> None:
        self._buf = bytearray()
        self._max = max_line

    def feed(self, data: bytes) -> list[bytes | DashboardError]:
        self._buf.extend(data)
        out: list[bytes | DashboardError] = []
        while (nl := self._buf.find(b"\n")) >= 0:
            out.append(bytes(self._buf[:nl]).rstrip(b"\r"))
            del self._buf[:nl + 1]
        if len(self._buf) > self._max:
            out.append(DashboardError(f"line longer than {self._max} bytes: "
                                      f"{bytes(self._buf[:60])!r}"))
            self._buf.clear()
        return out

    def clear(self) -> None:
        self._buf.clear()
