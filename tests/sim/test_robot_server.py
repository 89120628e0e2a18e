"""The simulated robot controller over a real loopback socket, in the real sim process."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from services.geometry import Pose
from services.robot import protocol as rp


class Client:
    def __init__(self, address, timeout: float = 5.0) -> None:
        self.sock = socket.create_connection(address, timeout=timeout)
        self.framer = rp.LineFramer()
        self.pending: list[bytes] = []

    def send(self, data: bytes | rp.Request) -> None:
        self.sock.sendall(data if isinstance(data, bytes) else rp.encode_request(data))

    def reply(self, timeout: float = 5.0) -> rp.Reply:
        deadline = time.monotonic() + timeout
        while not self.pending:
            self.sock.settimeout(max(0.01, deadline - time.monotonic()))
            data = self.sock.recv(4096)
            assert data, "controller closed the connection"
            self.pending.extend(x for x in self.framer.feed(data) if isinstance(x, bytes))
        return rp.decode_reply(self.pending.pop(0))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def robot(sim):
    c = Client(sim.robot_address)
    yield c
    c.close()


def _movel(i, x, y, z, speed, rx=180.0, ry=0.0, rz=0.0):
    return rp.MoveL(i, Pose(x, y, z, rx, ry, rz), speed)


def test_ping_and_pose_at_home(robot):
    robot.send(rp.Ping(1))
    assert robot.reply() == rp.Ok(1)
    robot.send(rp.GetPose(2))
    rep = robot.reply()
    assert isinstance(rep, rp.Ok) and rep.id == 2
    assert np.allclose(rep.values, (450, 0, 400, 180, 0, 0), atol=1e-3)


def test_move_takes_distance_over_speed_and_the_pose_moves_meanwhile(robot, sim):
    t0 = time.monotonic()
    # 100 mm at 100 mm/s: a second of motion, so that the ground-truth query below still
    # lands mid-motion on a loaded machine (at 200 mm/s it failed at load 9 on 2 cores)
    robot.send(_movel(1, 450, 80, 340, 100.0))
    assert robot.reply() == rp.Ok(1)
    time.sleep(0.2)
    robot.send(rp.GetPose(2))
    mid = robot.reply()
    assert 5.0 < mid.values[1] < 75.0, mid  # part-way along y
    assert sim.truth()["moving"] is True
    assert robot.reply(timeout=4.0) == rp.Done(1)
    took = time.monotonic() - t0
    assert 0.95 < took < 2.0, took  # 1 s of motion; generous upper bound for a loaded machine
    robot.send(rp.GetPose(3))
    assert np.allclose(robot.reply().values[:3], (450, 80, 340), atol=1e-3)
    assert sim.truth()["moving"] is False


def test_rotation_is_limited_to_90_deg_per_s(robot):
    t0 = time.monotonic()
    robot.send(_movel(1, 450, 0, 400, 500.0, rz=90.0))  # no travel, 90 deg of turn
    assert robot.reply() == rp.Ok(1)
    assert robot.reply(timeout=3.0) == rp.Done(1)
    took = time.monotonic() - t0
    assert 0.9 < took < 1.5, took


@pytest.mark.parametrize("target, why", [
    ((0.0, 0.0, 500.0), "dead zone"),     # 150 mm from the shoulder
    ((950.0, 0.0, 350.0), "reach"),       # 950 mm from the shoulder
    ((450.0, 0.0, 10.0), "below"),        # under the 20 mm floor
])
def test_unreachable_targets_are_refused_with_201(robot, target, why):
    robot.send(_movel(5, *target, 100.0))
    rep = robot.reply()
    assert isinstance(rep, rp.Error) and (rep.id, rep.code) == (5, 201) and why in rep.text
    robot.send(rp.GetPose(6))
    assert np.allclose(robot.reply().values[:3], (450, 0, 400), atol=1e-3)


def test_too_fast_is_refused_with_202(robot):
    robot.send(_movel(1, 450, 10, 400, 1500.0))
    rep = robot.reply()
    assert (rep.id, rep.code) == (1, 202)


def test_busy_then_stop(robot, sim):
    robot.send(_movel(1, 450, 150, 300, 100.0))
    assert robot.reply() == rp.Ok(1)
    robot.send(_movel(2, 450, 0, 300, 100.0))
    busy = robot.reply()
    assert (busy.id, busy.code) == (2, 301)
    time.sleep(0.3)
    robot.send(rp.Stop(3))
    first, second = robot.reply(), robot.reply()
    assert isinstance(first, rp.Error) and (first.id, first.code) == (1, 302)
    assert second == rp.Ok(3)
    robot.send(rp.GetPose(4))
    y = robot.reply().values[1]
    time.sleep(0.3)
    robot.send(rp.GetPose(5))
    assert robot.reply().values[1] == pytest.approx(y, abs=1e-3)  # stopped where it was
    assert 10.0 < y < 60.0


def test_duplicate_id_is_refused_with_103(robot):
    robot.send(rp.Ping(9))
    assert robot.reply() == rp.Ok(9)
    robot.send(rp.GetPose(9))
    rep = robot.reply()
    assert (rep.id, rep.code) == (9, 103)


def test_malformed_lines_get_errors_and_the_connection_stays_up(robot):
    robot.send(b"hello\n")
    rep = robot.reply()
    assert isinstance(rep, rp.Error) and (rep.id, rep.code) == (0, 100)
    robot.send(b"7 JUMP\n")
    rep = robot.reply()
    assert (rep.id, rep.code) == (7, 101)
    robot.send(b"8 MOVEL 1 2 3\n")
    rep = robot.reply()
    assert (rep.id, rep.code) == (8, 102)
    robot.send(b"10 MOVEL 450 0 400 180 0 0 nan\n")
    rep = robot.reply()
    assert (rep.id, rep.code) == (10, 102)
    robot.send(b"\xff\xfe garbage\n" + b"x" * 600 + b"\n")
    assert robot.reply().code == 100
    assert robot.reply().code == 100
    robot.send(rp.Ping(11))
    assert robot.reply() == rp.Ok(11)


def test_motion_state_is_shared_between_clients(sim, robot):
    other = Client(sim.robot_address)
    try:
        robot.send(_movel(1, 450, 60, 400, 100.0))
        assert robot.reply() == rp.Ok(1)
        other.send(_movel(1, 450, 0, 350, 100.0))  # its own id space, but the arm is busy
        rep = other.reply()
        assert (rep.id, rep.code) == (1, 301)
        other.send(rp.Stop(2))
        assert other.reply() == rp.Ok(2)
        rep = robot.reply()
        assert (rep.id, rep.code) == (1, 302)  # the mover hears about the stop
    finally:
        other.close()


def test_server_down_and_up_on_the_same_port(sim, robot):
    robot.send(_movel(1, 450, 100, 350, 100.0))
    assert robot.reply() == rp.Ok(1)
    time.sleep(0.2)
    sim.control("robot_server", up=False)
    robot.sock.settimeout(2.0)
    assert robot.sock.recv(100) == b""  # our connection was closed
    with pytest.raises(OSError):
        socket.create_connection(sim.robot_address, timeout=1.0).close()
    t1 = sim.truth()
    assert t1["moving"] is False and t1["robot_server_up"] is False
    time.sleep(0.2)
    assert sim.truth()["flange"] == t1["flange"]  # stopped at once, as on power loss
    assert 5.0 < t1["flange"][1] < 60.0
    sim.control("robot_server", up=True)
    again = Client(sim.robot_address)
    try:
        again.send(rp.Ping(1))
        assert again.reply() == rp.Ok(1)
    finally:
        again.close()


def test_muted_controller_keeps_the_connection_and_discards_requests(sim, robot):
    sim.control("robot_mute", mute=True)
    robot.send(rp.Ping(1))
    robot.send(_movel(2, 450, 100, 350, 100.0))
    with pytest.raises(TimeoutError):
        robot.reply(timeout=0.5)  # nothing comes back, and the connection stays open
    assert sim.truth()["moving"] is False  # the discarded move was not carried out
    sim.control("robot_mute", mute=False)
    robot.send(rp.Ping(3))
    assert robot.reply() == rp.Ok(3)  # answers again; the discarded requests stay unanswered
