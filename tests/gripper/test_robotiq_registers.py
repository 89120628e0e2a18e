"""The Robotiq register map, its units per model and the RTU framing, without a port."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymodbus.pdu.register_message import ReadInputRegistersResponse

from services.gripper.robotiq import registers as rq
from services.gripper.robotiq.rtu import CrcError, LineNoise, RtuStream


@pytest.mark.parametrize("model, stroke, fmin, fmax", [("2F-85", 85.0, 20.0, 235.0),
                                                      ("2F-140", 140.0, 10.0, 125.0)])
def test_units_of_each_model_span_the_registers(model, stroke, fmin, fmax):
    spec = rq.model_spec(model)
    assert spec.opening_to_count(stroke) == 0 and spec.opening_to_count(0.0) == 255
    assert spec.count_to_opening(0) == stroke and spec.count_to_opening(255) == 0.0
    assert spec.force_to_count(fmin) == 0 and spec.force_to_count(fmax) == 255
    assert spec.count_to_force(255) == fmax
    # one position count is the stroke / 255: a width is read back within half of it
    assert abs(spec.count_to_opening(spec.opening_to_count(32.0)) - 32.0) <= stroke / 510


@pytest.mark.parametrize("force", [8.0, 236.0, float("nan"), "x"])
def test_a_force_outside_the_2f85_range_is_refused_with_the_range(force):
    with pytest.raises(rq.RobotiqRangeError,
                       match=r"2F-85's grip force must be a number in \[20, 235\] N, got "):
        rq.MODELS["2F-85"].force_to_count(force)


def test_unknown_model_is_named():
    with pytest.raises(rq.RobotiqRangeError, match="'2F-999' is not one of 2F-85, 2F-140"):
        rq.model_spec("2F-999")


def test_request_registers_follow_the_manual_byte_order():
    req = rq.Request(rACT=1, rGTO=1, rPR=0xFF, rSP=0x80, rFR=0x40)
    # byte 0 = 0b00001001 (rGTO, rACT), byte 3 = rPR, byte 4 = rSP, byte 5 = rFR
    assert req.to_registers() == [0x0900, 0x00FF, 0x8040]
    assert rq.Request.from_registers(req.to_registers()) == req


# correctness, not speed: the machine is shared, and a loaded one draws slowly
@settings(suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.builds(rq.RegisterStatus, gACT=st.integers(0, 1), gGTO=st.integers(0, 1),
                 gSTA=st.integers(0, 3), gOBJ=st.integers(0, 3), gFLT=st.integers(0, 15),
                 kFLT=st.integers(0, 15), gPR=st.integers(0, 255), gPO=st.integers(0, 255),
                 gCU=st.integers(0, 255)))
def test_status_registers_round_trip(regs):
    assert rq.RegisterStatus.from_registers(regs.to_registers()) == regs


def test_held_and_nothing_held_come_from_gobj():
    spec = rq.MODELS["2F-85"]

    def status(gobj, gpr=255):
        regs = rq.RegisterStatus(gACT=1, gGTO=1, gSTA=3, gOBJ=gobj, gPR=gpr, gPO=160)
        return rq.RobotiqStatus.from_registers(1, regs, spec, requested_force_n=30.0)
    assert (status(2).held, status(2).state, status(2).force_n) == (True, "HOLDING", 30.0)
    assert (status(3).held, status(3).state, status(3).force_n) == (False, "EMPTY", 0.0)
    assert status(3, gpr=0).state == "OPEN" and status(0).state == "CLOSING"


def test_faults_are_quoted_with_the_manuals_meaning():
    assert rq.describe_fault(0x0E) == "0x0E (major fault: overcurrent triggered)"
    assert "activation bit must be set" in rq.describe_fault(0x07)
    assert rq.describe_fault(0x03) == "0x03 (code not in the manual)"


def _reply_frame() -> bytes:
    pdu = ReadInputRegistersResponse(registers=[0x3900, 0x00FF, 0xA00A], dev_id=9)
    return RtuStream(server=True).encode(pdu)


@pytest.mark.parametrize("cut", [1, 3, 7, 10])
def test_a_frame_in_chunks_is_one_frame(cut):
    frame, rtu = _reply_frame(), RtuStream(server=False)
    assert rtu.feed(frame[:cut]) == []
    (pdu,) = rtu.feed(frame[cut:])
    assert pdu.dev_id == 9 and pdu.registers == [0x3900, 0x00FF, 0xA00A]


def test_a_corrupted_crc_is_a_typed_error_holding_the_bytes():
    frame = bytearray(_reply_frame())
    frame[-1] ^= 1
    (err,) = RtuStream(server=False).feed(bytes(frame))
    assert isinstance(err, CrcError) and err.data == bytes(frame)
    assert "CRC check failed" in str(err) and bytes(frame)[:2].hex() in str(err).replace(" ", "")


def test_bytes_with_no_frame_are_line_noise():
    (err,) = RtuStream(server=False).feed(b"\x00" * 300)
    assert isinstance(err, LineNoise)
