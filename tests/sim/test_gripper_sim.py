"""The simulated gripper over its real pseudo-terminal, driven with pyserial."""

from __future__ import annotations

import time

import pytest
import serial

from services.gripper import protocol as gp


class Port:
    def __init__(self, path: str) -> None:
        self.ser = serial.Serial(path, 115200, bytesize=8, parity="N", stopbits=1, timeout=0.1)
        self.ser.reset_input_buffer()
        self.framer = gp.SentenceFramer()
        self.pending: list = []

    def send(self, msg) -> None:
        self.ser.write(msg if isinstance(msg, bytes) else gp.encode(msg))

    def reply(self, timeout: float = 4.0):
        deadline = time.monotonic() + timeout
        while not self.pending:
            assert time.monotonic() < deadline, "no reply from the gripper"
            data = self.ser.read(256)
            for item in self.framer.feed(data):
                self.pending.append(item if isinstance(item, gp.GripperProtocolError)
                                    else gp.decode_reply(item))
        return self.pending.pop(0)

    def status(self, seq: int) -> gp.Status:
        self.send(gp.QueryStatus(seq))
        rep = self.reply()
        assert isinstance(rep, gp.Status) and rep.seq == seq
        return rep


@pytest.fixture
def port(sim):
    p = Port(sim.gripper_port)
    yield p
    p.ser.close()


def _over(sim, name: str, tip_z: float = 6.0):
    o = next(o for o in sim.truth()["objects"] if o["name"] == name)
    # flange z axis down; flange x (the closing axis) along the object's short side
    sim.control("teleport", pose=[o["x"], o["y"], tip_z + 140.0, 180.0, 0.0, -o["yaw_deg"]])
    return o


def test_status_at_start(port):
    st = port.status(1)
    assert (st.opening_mm, st.force_n, st.held, st.fault, st.state) == (85.0, 0.0, False, 0, "OPEN")


def test_close_on_an_object_holds_it_and_it_moves_with_the_flange(sim, port):
    _over(sim, "yellow_clip")
    t0 = time.monotonic()
    port.send(gp.Close(2, 20.0))
    assert port.reply() == gp.Ack(2, "CLOSE")
    assert port.reply(timeout=4.0) == gp.MotionDone(2, "CLOSE")
    took = time.monotonic() - t0
    assert 1.0 < took < 2.0, took  # (85 - 32) / 50 s closing, then 20 N at 3 N/mm
    st = port.status(3)
    assert (st.state, st.held, st.force_n) == ("HOLDING", True, 20.0)
    assert st.opening_mm == pytest.approx(32.0, abs=0.01)  # contact width = clip width
    flange = sim.truth()["flange"]
    sim.control("teleport", pose=[flange[0] + 50, flange[1], 300.0, 180.0, 0.0, flange[5]])
    clip = next(o for o in sim.truth()["objects"] if o["name"] == "yellow_clip")
    assert clip["held"] and clip["z"] == pytest.approx(300.0 - 140.0 - 6.0, abs=1e-6)


def test_open_drops_the_held_object_straight_down(sim, port):
    before = _over(sim, "white_clip")
    port.send(gp.Close(1, 10.0))
    assert port.reply() == gp.Ack(1, "CLOSE")
    assert port.reply() == gp.MotionDone(1, "CLOSE")
    f = sim.truth()["flange"]
    sim.control("teleport", pose=[f[0] + 30, f[1] - 20, 250.0, 180.0, 0.0, f[5] + 40])
    port.send(gp.Open(2))
    assert port.reply() == gp.Ack(2, "OPEN")
    clip = next(o for o in sim.truth()["objects"] if o["name"] == "white_clip")
    assert not clip["held"] and clip["z"] == 0.0
    assert (clip["x"], clip["y"]) == pytest.approx((before["x"] + 30, before["y"] - 20), abs=1e-6)
    turn = (clip["yaw_deg"] - (before["yaw_deg"] - 40.0) + 180.0) % 360.0 - 180.0
    assert abs(turn) < 1e-6
    assert port.reply() == gp.MotionDone(2, "OPEN")
    st = port.status(3)
    assert (st.state, st.held, st.opening_mm) == ("OPEN", False, 85.0)


def test_close_on_nothing_ends_empty(sim, port):
    sim.control("teleport", pose=[450.0, 0.0, 300.0, 180.0, 0.0, 0.0])  # tip 160 mm above the table
    port.send(gp.Close(4, 15.0))
    assert port.reply() == gp.Ack(4, "CLOSE")
    assert port.reply(timeout=4.0) == gp.MotionDone(4, "CLOSE")
    st = port.status(5)
    assert (st.state, st.held, st.opening_mm, st.force_n) == ("EMPTY", False, 0.0, 0.0)


def test_an_object_wider_than_the_opening_is_not_between_the_fingers(sim, port):
    o = next(o for o in sim.truth()["objects"] if o["name"] == "yellow_clip")
    # fingers along the clip's long side (64 mm): fits in 85 mm, so it is gripped at 64 mm
    sim.control("teleport", pose=[o["x"], o["y"], 146.0, 180.0, 0.0, -o["yaw_deg"] - 90.0])
    port.send(gp.Close(1, 5.0))
    assert port.reply() == gp.Ack(1, "CLOSE")
    assert port.reply() == gp.MotionDone(1, "CLOSE")
    assert port.status(2).opening_mm == pytest.approx(64.0, abs=0.01)


def test_stop_interrupts_a_motion(sim, port):
    sim.control("teleport", pose=[450.0, 0.0, 300.0, 180.0, 0.0, 0.0])
    port.send(gp.Close(1, 15.0))
    assert port.reply() == gp.Ack(1, "CLOSE")
    time.sleep(0.3)
    port.send(gp.Close(2, 15.0))
    rep = port.reply()
    assert isinstance(rep, gp.Nak) and (rep.seq, rep.code) == (2, gp.NakCode.BUSY)
    port.send(gp.StopFingers(3))
    assert port.reply() == gp.Ack(3, "STOP")
    assert port.reply() == gp.MotionDone(1, "CLOSE")
    st = port.status(4)
    assert st.state == "STOPPED" and 50.0 < st.opening_mm < 80.0


def test_bad_checksum_gets_nak_10_with_the_seq(port):
    port.send(b"$STATUS,42*00\r\n")
    rep = port.reply()
    assert isinstance(rep, gp.Nak) and (rep.seq, rep.code) == (42, gp.NakCode.CHECKSUM)


@pytest.mark.parametrize("body, code, seq", [
    (b"WAVE,5", gp.NakCode.UNKNOWN, 5),
    (b"CLOSE,6,99", gp.NakCode.BAD_ARGUMENT, 6),
    (b"CLOSE,x7,10", gp.NakCode.BAD_ARGUMENT, 0),
    (b"OPEN,8,1", gp.NakCode.BAD_ARGUMENT, 8),
])
def test_bad_commands_get_the_right_nak(port, body, code, seq):
    port.send(b"$" + body + b"*" + f"{gp.checksum(body):02X}".encode() + b"\r\n")
    rep = port.reply()
    assert isinstance(rep, gp.Nak) and (rep.seq, rep.code) == (seq, code)


def test_garbage_does_not_kill_the_gripper(sim, port):
    port.send(bytes(range(256)) * 4 + b"\r\n$$$***\r\n$CLOSE,1*\r\n" + b"A" * 300 + b"\r\n")
    time.sleep(0.3)
    sim.control("gripper_inject", hex=(b"\x00\xff$$*\r\n" * 3).hex(), to="gripper")
    naks = []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        try:
            naks.append(port.reply(timeout=0.3))
        except AssertionError:
            break
    assert naks and all(isinstance(n, gp.Nak) and n.code == gp.NakCode.MALFORMED for n in naks)
    st = port.status(77)
    assert st.state == "OPEN"


def test_injection_towards_the_host_arrives_unchanged(sim, port):
    raw = b"\x00\xff\r\n$NOISE*ZZ\r\n"
    sim.control("gripper_inject", hex=raw.hex())
    got = b""
    deadline = time.monotonic() + 2.0
    while len(got) < len(raw) and time.monotonic() < deadline:
        got += port.ser.read(64)
    assert got == raw  # raw mode: no CR/LF translation, no echo


def test_fault_refuses_motion_until_cleared(sim, port):
    sim.control("gripper_fault", fault=2)
    port.send(gp.Open(1))
    rep = port.reply()
    assert isinstance(rep, gp.Nak) and rep.code == gp.NakCode.FAULT
    st = port.status(2)
    assert (st.state, st.fault) == ("FAULT", 2)
    sim.control("gripper_fault", fault=0)
    port.send(gp.Open(3))
    assert port.reply() == gp.Ack(3, "OPEN")


def test_muted_gripper_sends_nothing_and_stays_put(sim, port):
    sim.control("gripper_mute", mute=True)
    port.send(gp.QueryStatus(1))
    port.send(gp.Close(2, 10.0))
    with pytest.raises(AssertionError, match="no reply"):
        port.reply(timeout=0.5)
    g = sim.truth()["gripper"]
    assert sim.truth()["gripper_muted"] is True and (g["state"], g["opening_mm"]) == ("OPEN", 85.0)
    sim.control("gripper_mute", mute=False)
    assert port.status(3).state == "OPEN"  # answers again; the lost commands stay lost
