"""Gripper microcontroller protocol: NMEA-style ASCII sentences over RS-232, 115200 8N1.

Pure functions over bytes; see ``docs/protocols.md``. A sentence is::

    $<BODY>*<HH>\\r\\n

where ``BODY`` is comma-separated fields and ``HH`` is the XOR of every byte of
``BODY`` as two upper-case hex digits (the NMEA 0183 checksum). The first field is the
sentence type, the second a sequence number ``1..65535`` chosen by the host and echoed
by the gripper.

Host -> gripper::

    $OPEN,<seq>*HH                open fully
    $CLOSE,<seq>,<force N>*HH     close until the fingers press with <force> newtons
    $STATUS,<seq>*HH              ask for a status sentence
    $STOP,<seq>*HH                stop the fingers where they are

Gripper -> host::

    $ACK,<seq>,<TYPE>*HH                                   command accepted
    $DONE,<seq>,<TYPE>*HH                                  motion of command <seq> finished
    $STA,<seq>,<opening mm>,<force N>,<held 0|1>,<fault>,<state>*HH
    $NAK,<seq>,<code>,<text>*HH                            refused, see NakCode
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "MAX_SENTENCE",
    "MAX_SEQ",
    "MAX_FORCE_N",
    "STATES",
    "NakCode",
    "Fault",
    "GripperProtocolError",
    "ChecksumError",
    "MalformedSentence",
    "UnknownSentence",
    "BadField",
    "SentenceTooLong",
    "Open",
    "Close",
    "QueryStatus",
    "StopFingers",
    "Ack",
    "MotionDone",
    "Status",
    "Nak",
    "checksum",
    "encode",
    "decode_command",
    "decode_reply",
    "SentenceFramer",
]

MAX_SENTENCE = 82  # NMEA 0183's limit, terminator included
MAX_SEQ = 65535
MAX_FORCE_N = 40.0
STATES = ("OPEN", "OPENING", "CLOSING", "HOLDING", "EMPTY", "STOPPED", "FAULT")
# A field number: optional sign, decimal digits with an optional point. Python's float()
# also takes '1_0', 'inf', ' 1', 'nan', which the wire does not.
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_HEX2 = re.compile(rb"[0-9A-Fa-f]{2}")


class NakCode(IntEnum):
    CHECKSUM = 10
    MALFORMED = 11
    UNKNOWN = 12
    BAD_ARGUMENT = 13
    BUSY = 20
    FAULT = 30


class Fault(IntEnum):
    NONE = 0
    OVERFORCE = 1
    JAM = 2
    MOTOR = 3


class GripperProtocolError(ValueError):
    """A sentence that is not valid protocol. ``sentence`` holds what arrived."""

    def __init__(self, message: str, sentence: bytes = b"") -> None:
        shown = sentence[:90].decode("ascii", "backslashreplace")
        super().__init__(f"{message}: {shown!r}" if sentence else message)
        self.sentence = sentence


class ChecksumError(GripperProtocolError):
    pass


class MalformedSentence(GripperProtocolError):
    pass


class UnknownSentence(GripperProtocolError):
    pass


class BadField(GripperProtocolError):
    pass


class SentenceTooLong(GripperProtocolError):
    pass


# --- commands -----------------------------------------------------------------------------

@dataclass(frozen=True)
class Open:
    seq: int


@dataclass(frozen=True)
class Close:
    seq: int
    force_n: float


@dataclass(frozen=True)
class QueryStatus:
    seq: int


@dataclass(frozen=True)
class StopFingers:
    seq: int


Command = Open | Close | QueryStatus | StopFingers
_COMMAND_TYPES = {"OPEN": Open, "CLOSE": Close, "STATUS": QueryStatus, "STOP": StopFingers}
_TYPE_OF = {v: k for k, v in _COMMAND_TYPES.items()}

# --- replies ------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ack:
    seq: int
    command: str


@dataclass(frozen=True)
class MotionDone:
    seq: int
    command: str


@dataclass(frozen=True)
class Status:
    seq: int
    opening_mm: float
    force_n: float
    held: bool
    fault: int
    state: str


@dataclass(frozen=True)
class Nak:
    seq: int
    code: int
    text: str


Reply = Ack | MotionDone | Status | Nak


def checksum(body: bytes) -> int:
    """NMEA XOR checksum of ``body`` (the bytes between ``$`` and ``*``).

    >>> f"{checksum(b'STATUS,1'):02X}"
    '09'
    """
    c = 0
    for b in body:
        c ^= b
    return c


def _check_seq(seq: int) -> int:
    if not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq <= MAX_SEQ:
        raise BadField(f"seq must be an integer in 0..{MAX_SEQ}, got {seq!r}")
    return seq


def _num(v: float, what: str) -> str:
    if not math.isfinite(v):
        raise BadField(f"{what} must be finite, got {v!r}")
    return f"{v:.2f}"


def _frame(fields: list[str]) -> bytes:
    text = ",".join(fields)
    if not text.isascii() or any(ord(c) < 32 or c in "$*" for c in text):
        raise BadField(f"fields must be printable ASCII without $ or *: {fields!r}")
    body = text.encode("ascii")
    out = b"$" + body + b"*" + f"{checksum(body):02X}".encode() + b"\r\n"
    if len(out) > MAX_SENTENCE:
        raise SentenceTooLong(f"sentence longer than {MAX_SENTENCE} bytes", out)
    return out


def encode(msg: Command | Reply) -> bytes:
    """Encode a command or a reply as one sentence, ``\\r\\n`` included."""
    if not isinstance(msg, (Open, Close, QueryStatus, StopFingers, Ack, MotionDone, Status, Nak)):
        raise TypeError(f"not a gripper message: {msg!r}")
    seq = _check_seq(msg.seq)
    if isinstance(msg, Close):
        if not (math.isfinite(msg.force_n) and 0 < msg.force_n <= MAX_FORCE_N):
            raise BadField(f"close force must be in (0, {MAX_FORCE_N}] N, got {msg.force_n!r}")
        return _frame(["CLOSE", str(seq), _num(msg.force_n, "force")])
    if type(msg) in _TYPE_OF:
        return _frame([_TYPE_OF[type(msg)], str(seq)])
    if isinstance(msg, (Ack, MotionDone)):
        if msg.command not in _COMMAND_TYPES:
            raise BadField(f"unknown command type {msg.command!r}")
        return _frame(["ACK" if isinstance(msg, Ack) else "DONE", str(seq), msg.command])
    if isinstance(msg, Status):
        if msg.state not in STATES:
            raise BadField(f"state must be one of {STATES}, got {msg.state!r}")
        if int(msg.fault) < 0:
            raise BadField(f"fault must be a non-negative code, got {msg.fault!r}")
        return _frame(["STA", str(seq), _num(msg.opening_mm, "opening"), _num(msg.force_n, "force"),
                       "1" if msg.held else "0", str(int(msg.fault)), msg.state])
    if isinstance(msg, Nak):
        if int(msg.code) < 0:
            raise BadField(f"NAK code must be non-negative, got {msg.code!r}")
        text = msg.text.replace(",", ";")
        return _frame(["NAK", str(seq), str(int(msg.code)), text])
    raise TypeError(f"not a gripper message: {msg!r}")


def _fields(sentence: bytes) -> list[str]:
    s = sentence.rstrip(b"\r\n")
    if len(s) + 2 > MAX_SENTENCE:
        raise SentenceTooLong(f"sentence longer than {MAX_SENTENCE} bytes", sentence)
    if not s.startswith(b"$"):
        raise MalformedSentence("a sentence starts with '$'", sentence)
    star = s.rfind(b"*")
    if star < 0 or len(s) - star != 3:
        raise MalformedSentence("a sentence ends with '*HH'", sentence)
    body, hh = s[1:star], s[star + 1:]
    if not _HEX2.fullmatch(hh):
        raise MalformedSentence(f"checksum {hh!r} is not two hex digits", sentence)
    want = int(hh, 16)
    if not body.isascii() or any(b < 32 for b in body) or b"$" in body or b"*" in body:
        raise MalformedSentence("body holds bytes that are not printable ASCII", sentence)
    got = checksum(body)
    if got != want:
        raise ChecksumError(f"checksum {want:02X} given, {got:02X} computed", sentence)
    fields = body.decode("ascii").split(",")
    if len(fields) < 2:
        raise MalformedSentence("a sentence is '<TYPE>,<seq>[,...]'", sentence)
    return fields


def _seq(tok: str, sentence: bytes) -> int:
    if not tok.isdigit() or int(tok) > MAX_SEQ:
        raise BadField(f"seq must be 0..{MAX_SEQ}, got {tok!r}", sentence)
    return int(tok)


def _float(tok: str, what: str, sentence: bytes) -> float:
    if not _NUMBER.fullmatch(tok):
        raise BadField(f"{what} {tok!r} is not a number", sentence)
    v = float(tok)
    if not math.isfinite(v):
        raise BadField(f"{what} {tok!r} is not finite", sentence)
    return v


def decode_command(sentence: bytes) -> Command:
    """Parse a host -> gripper sentence."""
    f = _fields(sentence)
    kind, seq = f[0], _seq(f[1], sentence)
    if kind not in _COMMAND_TYPES:
        raise UnknownSentence(f"unknown command {kind!r}", sentence)
    if kind == "CLOSE":
        if len(f) != 3:
            raise BadField("CLOSE takes a force", sentence)
        force = _float(f[2], "force", sentence)
        if not 0 < force <= MAX_FORCE_N:
            raise BadField(f"force must be in (0, {MAX_FORCE_N}] N, got {force}", sentence)
        return Close(seq, force)
    if len(f) != 2:
        raise BadField(f"{kind} takes no arguments", sentence)
    return _COMMAND_TYPES[kind](seq)


def decode_reply(sentence: bytes) -> Reply:
    """Parse a gripper -> host sentence."""
    f = _fields(sentence)
    kind, seq = f[0], _seq(f[1], sentence)
    if kind in ("ACK", "DONE"):
        if len(f) != 3 or f[2] not in _COMMAND_TYPES:
            raise BadField(f"{kind} names one command type", sentence)
        return (Ack if kind == "ACK" else MotionDone)(seq, f[2])
    if kind == "STA":
        if len(f) != 7:
            raise BadField(f"STA has 7 fields, got {len(f)}", sentence)
        if f[4] not in ("0", "1"):
            raise BadField(f"held must be 0 or 1, got {f[4]!r}", sentence)
        if not f[5].isdigit():
            raise BadField(f"fault must be an integer, got {f[5]!r}", sentence)
        if f[6] not in STATES:
            raise BadField(f"unknown state {f[6]!r}", sentence)
        return Status(seq, _float(f[2], "opening", sentence), _float(f[3], "force", sentence),
                      f[4] == "1", int(f[5]), f[6])
    if kind == "NAK":
        if len(f) < 3 or not f[2].isdigit():
            raise BadField("NAK is 'NAK,<seq>,<code>,<text>'", sentence)
        return Nak(seq, int(f[2]), ",".join(f[3:]))
    raise UnknownSentence(f"unknown reply {kind!r}", sentence)


class SentenceFramer:
    """Splits a serial byte stream into sentences, whatever the chunking.

    A sentence runs from ``$`` to the next ``\\n`` (one ``\\r`` before it is removed).
    Errors, reported in arrival order among the sentences:

    * bytes outside a sentence (line noise) -> one :class:`MalformedSentence` per run,
      a run ending at ``$``, at ``\\n`` or after :data:`MAX_SENTENCE` bytes; blanks
      between sentences are not noise;
    * a ``$`` inside a sentence -> the cut-off sentence as a :class:`MalformedSentence`
      ("truncated sentence"), and a new sentence starts there;
    * a sentence longer than :data:`MAX_SENTENCE` without a terminator ->
      :class:`SentenceTooLong`; its bytes are dropped up to the next ``\\n`` or ``$``.

    ``feed`` returns complete sentences (bytes, terminator removed) and errors. The
    result depends only on the bytes, never on how they were split into chunks.
    """

    _IDLE, _IN, _DISCARD = range(3)

    def __init__(self) -> None:
        self._buf = bytearray()    # the current sentence, from its '$'
        self._noise = bytearray()  # the current run of noise
        self._state = self._IDLE

    def _flush_noise(self, out: list) -> None:
        junk = bytes(self._noise).strip(b" \t\r\n")
        if junk:
            out.append(MalformedSentence("noise on the line", junk))
        self._noise.clear()

    def feed(self, data: bytes) -> list[bytes | GripperProtocolError]:
        out: list[bytes | GripperProtocolError] = []
        for b in bytes(data):
            if b == 0x24:  # '$'
                if self._state == self._IN:
                    out.append(MalformedSentence("truncated sentence", bytes(self._buf)))
                elif self._state == self._IDLE:
                    self._flush_noise(out)
                self._buf[:] = b"$"
                self._state = self._IN
            elif b == 0x0A:  # '\n'
                if self._state == self._IN:
                    s = bytes(self._buf)
                    out.append(s[:-1] if s.endswith(b"\r") else s)
                elif self._state == self._IDLE:
                    self._flush_noise(out)
                self._buf.clear()
                self._state = self._IDLE
            elif self._state == self._IN:
                self._buf.append(b)
                # MAX_SENTENCE counts CR LF; the CR may still be in the buffer
                if len(self._buf) > MAX_SENTENCE - 1:
                    out.append(SentenceTooLong(f"no terminator within {MAX_SENTENCE} bytes",
                                               bytes(self._buf)))
                    self._buf.clear()
                    self._state = self._DISCARD
            elif self._state == self._IDLE:
                self._noise.append(b)
                if len(self._noise) >= MAX_SENTENCE:
                    self._flush_noise(out)
        return out

    def clear(self) -> None:
        self._buf.clear()
        self._noise.clear()
        self._state = self._IDLE
