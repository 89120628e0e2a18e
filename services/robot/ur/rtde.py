"""RTDE (Real-Time Data Exchange, TCP port 30004), protocol version 2: a pure codec.

Written from Universal Robots' published RTDE guide. Every packet is::

    uint16 size (header included) | uint8 type | payload (big-endian)

Client -> controller            controller -> client
``V`` uint16 protocol version   ``V`` uint8 accepted
``v`` (empty)                   ``v`` uint32 major, minor, bugfix, build
``O`` float64 Hz, names         ``O`` uint8 recipe id, types (``NOT_FOUND`` for unknown)
``S`` (empty)                   ``S`` uint8 accepted
``P`` (empty)                   ``P`` uint8 accepted
                                ``U`` uint8 recipe id, then the recipe's values
                                ``M`` uint8 n, message, uint8 n, source, uint8 level

Names and types are comma-separated ASCII. Clients send the names with a trailing comma
(``ur_rtde`` does): :func:`decode_client` drops empty names, and a controller must answer
one type per real name.

The same type byte means a request one way and a reply the other, so decoding takes the
direction: :func:`decode_client` (what a controller reads) and :func:`decode_controller`
(what a client reads). Every malformed input raises an :class:`RTDEError` subclass that
names what arrived. :class:`RTDEFramer` cuts a byte stream into packets and resynchronises
after garbage by skipping to the next plausible header.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

__all__ = [
    "PROTOCOL_VERSION", "MAX_PACKET", "TYPES", "VARIABLE_TYPES",
    "REQUEST_PROTOCOL_VERSION", "GET_URCONTROL_VERSION", "TEXT_MESSAGE", "DATA_PACKAGE",
    "SETUP_OUTPUTS", "SETUP_INPUTS", "START", "PAUSE",
    "RTDEError", "BadPacket", "BadPayload", "UnknownPacket",
    "RequestProtocolVersion", "ProtocolVersionReply", "GetControllerVersion",
    "ControllerVersion", "SetupOutputs", "OutputSetup", "Start", "StartReply", "Pause",
    "PauseReply", "DataPackage", "TextMessage", "Recipe",
    "encode", "decode_client", "decode_controller", "encode_data", "decode_data",
    "RTDEFramer", "ROBOT_MODES", "SAFETY_MODES", "RUNTIME_STATES",
]

PROTOCOL_VERSION = 2
MAX_PACKET = 4096  # a recipe of every output of a CB3 / e-Series fits in ~1.5 kB

REQUEST_PROTOCOL_VERSION = 86  # 'V'
GET_URCONTROL_VERSION = 118    # 'v'
TEXT_MESSAGE = 77              # 'M'
DATA_PACKAGE = 85              # 'U'
SETUP_OUTPUTS = 79             # 'O'
SETUP_INPUTS = 73              # 'I'
START = 83                     # 'S'
PAUSE = 80                     # 'P'
_KNOWN = frozenset({REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION, TEXT_MESSAGE,
                    DATA_PACKAGE, SETUP_OUTPUTS, SETUP_INPUTS, START, PAUSE})

#: RTDE value types and their struct formats (big-endian).
TYPES: dict[str, str] = {
    "BOOL": "?", "UINT8": "B", "UINT32": "I", "UINT64": "Q", "INT32": "i", "DOUBLE": "d",
    "VECTOR3D": "3d", "VECTOR6D": "6d", "VECTOR6INT32": "6i", "VECTOR6UINT32": "6I",
}

#: The controller outputs the link and the simulator know, with their RTDE types.
VARIABLE_TYPES: dict[str, str] = {
    "timestamp": "DOUBLE",
    "actual_q": "VECTOR6D",
    "actual_qd": "VECTOR6D",
    "target_q": "VECTOR6D",
    "actual_TCP_pose": "VECTOR6D",
    "actual_TCP_speed": "VECTOR6D",
    "target_TCP_pose": "VECTOR6D",
    "target_TCP_speed": "VECTOR6D",
    "robot_mode": "INT32",
    "safety_mode": "INT32",
    "safety_status": "INT32",
    "runtime_state": "UINT32",
    "speed_scaling": "DOUBLE",
    "target_speed_fraction": "DOUBLE",
    "robot_status_bits": "UINT32",
    "safety_status_bits": "UINT32",
    **{f"output_int_register_{i}": "INT32" for i in range(48)},
    **{f"output_double_register_{i}": "DOUBLE" for i in range(48)},
}

#: RTDE ``robot_mode`` values (the Dashboard server names them the same).
ROBOT_MODES = {-1: "NO_CONTROLLER", 0: "DISCONNECTED", 1: "CONFIRM_SAFETY", 2: "BOOTING",
               3: "POWER_OFF", 4: "POWER_ON", 5: "IDLE", 6: "BACKDRIVE", 7: "RUNNING",
               8: "UPDATING_FIRMWARE"}
#: RTDE ``safety_mode`` / ``safety_status`` values.
SAFETY_MODES = {1: "NORMAL", 2: "REDUCED", 3: "PROTECTIVE_STOP", 4: "RECOVERY",
                5: "SAFEGUARD_STOP", 6: "SYSTEM_EMERGENCY_STOP", 7: "ROBOT_EMERGENCY_STOP",
                8: "VIOLATION", 9: "FAULT", 10: "VALIDATE_JOINT_ID",
                11: "UNDEFINED_SAFETY_MODE", 12: "AUTOMATIC_MODE_SAFEGUARD_STOP",
                13: "SYSTEM_THREE_POSITION_ENABLING_STOP"}
#: RTDE ``runtime_state`` values (the program's state).
RUNTIME_STATES = {0: "STOPPING", 1: "STOPPED", 2: "PLAYING", 3: "PAUSING", 4: "PAUSED",
                  5: "RESUMING"}


class RTDEError(ValueError):
    """Bytes that are not valid RTDE; ``data`` holds (the start of) what arrived."""

    def __init__(self, message: str, data: bytes = b"") -> None:
        super().__init__(f"{message}: {data[:40].hex(' ')}" if data else message)
        self.data = bytes(data)


class BadPacket(RTDEError):
    """A header that cannot start a packet (size out of range, unknown type)."""


class UnknownPacket(RTDEError):
    """A well-framed packet whose type this direction does not use."""


class BadPayload(RTDEError):
    """A packet whose payload does not fit its type."""


# --- messages -----------------------------------------------------------------------------

@dataclass(frozen=True)
class RequestProtocolVersion:
    version: int = PROTOCOL_VERSION


@dataclass(frozen=True)
class ProtocolVersionReply:
    accepted: bool


@dataclass(frozen=True)
class GetControllerVersion:
    pass


@dataclass(frozen=True)
class ControllerVersion:
    major: int
    minor: int
    bugfix: int
    build: int


@dataclass(frozen=True)
class SetupOutputs:
    frequency: float
    names: tuple[str, ...]


@dataclass(frozen=True)
class OutputSetup:
    recipe_id: int
    types: tuple[str, ...]


@dataclass(frozen=True)
class Start:
    pass


@dataclass(frozen=True)
class StartReply:
    accepted: bool


@dataclass(frozen=True)
class Pause:
    pass


@dataclass(frozen=True)
class PauseReply:
    accepted: bool


@dataclass(frozen=True)
class DataPackage:
    """A data package still in bytes: decoding needs the recipe (:func:`decode_data`)."""

    recipe_id: int
    data: bytes


@dataclass(frozen=True)
class TextMessage:
    message: str
    source: str
    level: int  # 0 exception, 1 error, 2 warning, 3 info


ClientMessage = RequestProtocolVersion | GetControllerVersion | SetupOutputs | Start | Pause
ControllerMessage = (ProtocolVersionReply | ControllerVersion | OutputSetup | StartReply
                     | PauseReply | DataPackage | TextMessage)


@dataclass(frozen=True)
class Recipe:
    """An output recipe: its id, the names asked for and the types the controller gave."""

    id: int
    names: tuple[str, ...]
    types: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.names) != len(self.types):
            raise BadPayload(f"recipe {self.id}: {len(self.names)} names but "
                             f"{len(self.types)} types")
        bad = [t for t in self.types if t not in TYPES]
        if bad:
            raise BadPayload(f"recipe {self.id}: types not in the RTDE guide: {bad}")
        object.__setattr__(self, "_fmt", ">" + "".join(TYPES[t] for t in self.types))

    @property
    def size(self) -> int:
        """Bytes of one data package's values (without the recipe id)."""
        return struct.calcsize(self._fmt)

    @property
    def packet_size(self) -> int:
        """Bytes of one whole ``U`` packet: header, recipe id, values."""
        return 4 + self.size


# --- encoding -----------------------------------------------------------------------------

def _names(names) -> bytes:
    text = ",".join(names)
    if not text.isascii() or any(c in text for c in "\r\n\0"):
        raise BadPayload(f"names must be ASCII without control characters, got {text[:60]!r}")
    return text.encode("ascii")


def _packet(ptype: int, payload: bytes) -> bytes:
    size = 3 + len(payload)
    if size > MAX_PACKET:
        raise BadPayload(f"packet of {size} bytes is longer than {MAX_PACKET}")
    return struct.pack(">HB", size, ptype) + payload


def _short_str(text: str, what: str) -> bytes:
    data = text.encode("utf-8")
    if len(data) > 255:
        raise BadPayload(f"{what} is {len(data)} bytes, longer than 255")
    return bytes([len(data)]) + data


def encode(msg: ClientMessage | ControllerMessage) -> bytes:
    """One packet, header included, for either direction's message."""
    if isinstance(msg, RequestProtocolVersion):
        if not 0 <= msg.version <= 0xFFFF:
            raise BadPayload(f"protocol version must be 0..65535, got {msg.version}")
        return _packet(REQUEST_PROTOCOL_VERSION, struct.pack(">H", msg.version))
    if isinstance(msg, ProtocolVersionReply):
        return _packet(REQUEST_PROTOCOL_VERSION, bytes([bool(msg.accepted)]))
    if isinstance(msg, GetControllerVersion):
        return _packet(GET_URCONTROL_VERSION, b"")
    if isinstance(msg, ControllerVersion):
        return _packet(GET_URCONTROL_VERSION, struct.pack(">4I", msg.major, msg.minor,
                                                          msg.bugfix, msg.build))
    if isinstance(msg, SetupOutputs):
        f = float(msg.frequency)
        if not math.isfinite(f) or f <= 0:
            raise BadPayload(f"output frequency must be a positive number, got {f!r}")
        return _packet(SETUP_OUTPUTS, struct.pack(">d", f) + _names(msg.names))
    if isinstance(msg, OutputSetup):
        if not 0 <= msg.recipe_id <= 255:
            raise BadPayload(f"recipe id must be 0..255, got {msg.recipe_id}")
        return _packet(SETUP_OUTPUTS, bytes([msg.recipe_id]) + _names(msg.types))
    if isinstance(msg, Start):
        return _packet(START, b"")
    if isinstance(msg, StartReply):
        return _packet(START, bytes([bool(msg.accepted)]))
    if isinstance(msg, Pause):
        return _packet(PAUSE, b"")
    if isinstance(msg, PauseReply):
        return _packet(PAUSE, bytes([bool(msg.accepted)]))
    if isinstance(msg, DataPackage):
        return _packet(DATA_PACKAGE, bytes([msg.recipe_id]) + msg.data)
    if isinstance(msg, TextMessage):
        if not 0 <= msg.level <= 255:
            raise BadPayload(f"text message level must be 0..255, got {msg.level}")
        return _packet(TEXT_MESSAGE, _short_str(msg.message, "message")
                       + _short_str(msg.source, "source") + bytes([msg.level]))
    raise TypeError(f"not an RTDE message: {msg!r}")


def encode_data(recipe: Recipe, values: dict) -> bytes:
    """A ``U`` packet of ``recipe`` with ``values`` (name -> number or sequence)."""
    flat: list = []
    for name, t in zip(recipe.names, recipe.types, strict=True):
        v = values[name]
        n = int(TYPES[t][0]) if TYPES[t][0].isdigit() else 1
        if n == 1:
            flat.append(v)
        else:
            v = tuple(v)
            if len(v) != n:
                raise BadPayload(f"{name} ({t}) takes {n} values, got {len(v)}")
            flat.extend(v)
    try:
        data = struct.pack(recipe._fmt, *flat)
    except struct.error as exc:
        raise BadPayload(f"values do not fit recipe {recipe.id}: {exc}") from None
    return encode(DataPackage(recipe.id, data))


# --- decoding -----------------------------------------------------------------------------

def _one_byte(payload: bytes, ptype: int) -> bool:
    if len(payload) != 1:
        raise BadPayload(f"packet {chr(ptype)!r} carries 1 byte, got {len(payload)}", payload)
    return bool(payload[0])


def _ascii_list(data: bytes, what: str) -> tuple[str, ...]:
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise BadPayload(f"{what} are not ASCII", data) from None
    if any(ord(c) < 32 for c in text):
        raise BadPayload(f"{what} hold control characters", data)
    return tuple(n.strip() for n in text.split(",") if n.strip())


def _split(packet: bytes) -> tuple[int, bytes]:
    if len(packet) < 3:
        raise BadPacket(f"a packet has at least 3 bytes, got {len(packet)}", packet)
    size, ptype = struct.unpack_from(">HB", packet)
    if size != len(packet):
        raise BadPacket(f"header says {size} bytes, the packet has {len(packet)}", packet)
    return ptype, packet[3:]


def decode_client(packet: bytes) -> ClientMessage:
    """A packet a client sent (what a controller reads)."""
    ptype, p = _split(packet)
    if ptype == REQUEST_PROTOCOL_VERSION:
        if len(p) != 2:
            raise BadPayload(f"'V' carries a uint16, got {len(p)} bytes", packet)
        return RequestProtocolVersion(struct.unpack(">H", p)[0])
    if ptype in (GET_URCONTROL_VERSION, START, PAUSE):
        if p:
            raise BadPayload(f"{chr(ptype)!r} carries nothing, got {len(p)} bytes", packet)
        return {GET_URCONTROL_VERSION: GetControllerVersion, START: Start, PAUSE: Pause}[ptype]()
    if ptype == SETUP_OUTPUTS:
        if len(p) < 8:
            raise BadPayload("'O' starts with a float64 frequency", packet)
        f = struct.unpack_from(">d", p)[0]
        if not math.isfinite(f) or f <= 0:
            raise BadPayload(f"'O' frequency must be a positive number, got {f!r}", packet)
        names = _ascii_list(p[8:], "'O' variable names")
        if not names:
            raise BadPayload("'O' names no variable", packet)
        return SetupOutputs(f, names)
    raise UnknownPacket(f"packet type {ptype} ({chr(ptype)!r}) is not a client request this "
                        "codec knows", packet)


def decode_controller(packet: bytes) -> ControllerMessage:
    """A packet a controller sent (what a client reads)."""
    ptype, p = _split(packet)
    if ptype == REQUEST_PROTOCOL_VERSION:
        return ProtocolVersionReply(_one_byte(p, ptype))
    if ptype == START:
        return StartReply(_one_byte(p, ptype))
    if ptype == PAUSE:
        return PauseReply(_one_byte(p, ptype))
    if ptype == GET_URCONTROL_VERSION:
        if len(p) != 16:
            raise BadPayload(f"'v' carries 4 uint32, got {len(p)} bytes", packet)
        return ControllerVersion(*struct.unpack(">4I", p))
    if ptype == SETUP_OUTPUTS:
        if not p:
            raise BadPayload("'O' reply starts with a recipe id", packet)
        return OutputSetup(p[0], _ascii_list(p[1:], "'O' variable types"))
    if ptype == DATA_PACKAGE:
        if not p:
            raise BadPayload("'U' starts with a recipe id", packet)
        return DataPackage(p[0], bytes(p[1:]))
    if ptype == TEXT_MESSAGE:
        try:
            n = p[0]
            msg = p[1:1 + n]
            m = p[1 + n]
            src = p[2 + n:2 + n + m]
            level = p[2 + n + m]
            if len(p) != 3 + n + m or len(msg) != n or len(src) != m:
                raise IndexError
        except IndexError:
            raise BadPayload("'M' is n, message, n, source, level", packet) from None
        return TextMessage(msg.decode("utf-8", "replace"), src.decode("utf-8", "replace"), level)
    raise UnknownPacket(f"packet type {ptype} ({chr(ptype)!r}) is not a controller message "
                        "this codec knows", packet)


def decode_data(recipe: Recipe, package: DataPackage) -> dict:
    """The values of a data package: name -> float/int/bool or tuple for vectors."""
    if package.recipe_id != recipe.id:
        raise BadPayload(f"data package of recipe {package.recipe_id}, expected {recipe.id}",
                         package.data)
    if len(package.data) != recipe.size:
        raise BadPayload(f"data package of recipe {recipe.id} has {len(package.data)} bytes, "
                         f"the recipe {recipe.size}", package.data)
    flat = struct.unpack(recipe._fmt, package.data)
    out, i = {}, 0
    for name, t in zip(recipe.names, recipe.types, strict=True):
        n = int(TYPES[t][0]) if TYPES[t][0].isdigit() else 1
        out[name] = flat[i] if n == 1 else tuple(flat[i:i + n])
        i += n
    return out


class RTDEFramer:
    """Cuts a byte stream into packets; after garbage, skips to the next plausible header.

    A header is plausible when its type is an RTDE type and its size is 3..MAX_PACKET;
    once :attr:`data_size` is set (the recipe's ``U`` packet size), a ``U`` header must
    have exactly that size. ``feed`` returns packets (bytes, header included) and
    :class:`BadPacket` errors (one per run of skipped bytes), in arrival order.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self.data_size: int | None = None
        self._skipped = bytearray()

    def _plausible(self, size: int, ptype: int) -> bool:
        if ptype not in _KNOWN or not 3 <= size <= MAX_PACKET:
            return False
        return not (ptype == DATA_PACKAGE and self.data_size is not None
                    and size != self.data_size)

    def feed(self, data: bytes) -> list[bytes | RTDEError]:
        out: list[bytes | RTDEError] = []
        self._buf.extend(data)
        while len(self._buf) >= 3:
            size, ptype = struct.unpack_from(">HB", self._buf)
            if not self._plausible(size, ptype):
                self._skipped.append(self._buf[0])
                del self._buf[0]
                continue
            if self._skipped:
                out.append(self._skip_error())
            if len(self._buf) < size:
                break
            out.append(bytes(self._buf[:size]))
            del self._buf[:size]
        return out

    def _skip_error(self) -> BadPacket:
        err = BadPacket(f"{len(self._skipped)} bytes that start no RTDE packet skipped",
                        bytes(self._skipped))
        self._skipped.clear()
        return err

    def clear(self) -> None:
        self._buf.clear()
        self._skipped.clear()
        self.data_size = None
