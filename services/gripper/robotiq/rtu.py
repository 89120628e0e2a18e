"""Modbus RTU frames from and to a byte stream, with pymodbus's framer and CRC (Qt-free).

pymodbus (``FramerRTU``, ``DecodePDU``) does the framing, the CRC-16 and the PDU
encoding; :class:`RtuStream` only keeps the bytes that have arrived and hands out whole
frames as pymodbus PDU objects, whatever the chunking, with a typed error for what is
not a frame. One class serves both ends: the console's link decodes responses
(``server=False``), the simulated gripper decodes requests (``server=True``).
"""

from __future__ import annotations

from pymodbus.framer import FramerRTU
from pymodbus.pdu import DecodePDU, ModbusPDU

__all__ = ["RtuError", "CrcError", "UndecodableFrame", "LineNoise", "RtuStream", "MAX_FRAME"]

MAX_FRAME = 256  # Modbus RTU's longest ADU


class RtuError(ValueError):
    """Bytes that are not a valid frame; ``data`` holds them."""

    def __init__(self, message: str, data: bytes = b"", *, dev_id: int = 0) -> None:
        shown = data[:40].hex(" ")
        super().__init__(f"{message}: {shown}" + (" ..." if len(data) > 40 else "")
                         if data else message)
        self.data = bytes(data)
        self.dev_id = dev_id


class CrcError(RtuError):
    """A frame whose CRC-16 does not match (the bytes were corrupted on the wire)."""


class UndecodableFrame(RtuError):
    """A frame with a good CRC whose PDU pymodbus cannot decode (e.g. a count of 0);
    ``function_code`` is its first PDU byte."""

    def __init__(self, message: str, data: bytes, *, dev_id: int, function_code: int) -> None:
        super().__init__(message, data, dev_id=dev_id)
        self.function_code = function_code


class LineNoise(RtuError):
    """Bytes in which no frame starts within :data:`MAX_FRAME` bytes."""


class RtuStream:
    """Whole Modbus RTU frames out of a byte stream.

    Parameters
    ----------
    server : bool, keyword-only
        True to decode requests (a slave), False to decode responses (a master).
    """

    def __init__(self, *, server: bool) -> None:
        self._decoder = DecodePDU(is_server=server)
        self._framer = FramerRTU(self._decoder)
        self._buf = bytearray()

    def encode(self, pdu: ModbusPDU) -> bytes:
        """The ADU of ``pdu`` (its ``dev_id`` first, CRC last); pymodbus raises
        ``ValueError`` for counts or addresses out of Modbus's range."""
        return self._framer.buildFrame(pdu)

    def feed(self, data: bytes) -> list[ModbusPDU | RtuError]:
        """Add ``data``; return the frames completed by it (PDUs with ``dev_id`` set) and
        the errors, in arrival order."""
        self._buf += data
        out: list[ModbusPDU | RtuError] = []
        while self._buf:
            used, dev_id, _tid, frame = self._framer.decode(bytes(self._buf))
            if used == 0:
                if len(self._buf) > MAX_FRAME:
                    out.append(LineNoise(f"no frame within {MAX_FRAME} bytes", bytes(self._buf)))
                    self._buf.clear()
                break
            chunk = bytes(self._buf[:used])
            del self._buf[:used]
            if not frame:
                out.append(CrcError("CRC check failed, frame dropped", chunk))
                continue
            pdu = self._decoder.decode(frame)
            if pdu is None:
                out.append(UndecodableFrame(f"function {frame[0]} frame not decodable", chunk,
                                            dev_id=dev_id, function_code=frame[0]))
                continue
            pdu.dev_id = dev_id
            out.append(pdu)
        return out

    def clear(self) -> bytes:
        """Forget the bytes of an unfinished frame; returns them."""
        left = bytes(self._buf)
        self._buf.clear()
        return left
