"""The simulated UR controller over raw sockets: free loopback address, RTDE refusals,
URScript outside the subset."""

from __future__ import annotations

import socket
import time

import pytest

from services.robot.ur import rtde
from services.sim.process import SimProcess
from services.sim.ur import RTDE_PORT, free_loopback_host


@pytest.fixture(scope="module")
def ur(tmp_path_factory):
    proc = SimProcess.start(seed=7, robot="ur", log_path=tmp_path_factory.mktemp("sim") / "sim.log",
                             timeout_s=60.0)  # a loaded machine starts it slowly
    try:
        yield proc
    finally:
        proc.stop()


def test_a_taken_loopback_address_is_skipped():
    host = free_loopback_host()
    s = socket.socket()
    try:
        s.bind((host, RTDE_PORT))
        other = free_loopback_host()
        assert other != host and other.startswith("127.0.0.")
    finally:
        s.close()


def _rtde_exchange(host, packets: list[bytes]) -> list:
    framer, out = rtde.RTDEFramer(), []
    with socket.create_connection((host, RTDE_PORT), timeout=3) as s:
        for p in packets:
            s.sendall(p)
            while True:
                items = framer.feed(s.recv(4096))
                if items:
                    out += [rtde.decode_controller(i) for i in items]
                    break
    return out


def test_rtde_refuses_an_unknown_version_and_a_recipe_it_cannot_serve(ur):
    host = ur.robot_endpoint["host"]
    replies = _rtde_exchange(host, [
        rtde.encode(rtde.RequestProtocolVersion(3)),
        rtde.encode(rtde.SetupOutputs(125.0, ("actual_TCP_pose", "warp_factor"))),
        rtde.encode(rtde.Start())])
    assert replies[0] == rtde.ProtocolVersionReply(False)
    assert replies[1].types == ("VECTOR6D", "NOT_FOUND")
    assert replies[2] == rtde.StartReply(False)


def _secondary(ur, program: bytes) -> None:
    with socket.create_connection((ur.robot_endpoint["host"], 30002), timeout=3) as s:
        s.sendall(program)
    time.sleep(0.3)


def test_a_program_outside_the_subset_does_not_start_and_an_unreachable_one_ends(ur):
    ur.control("home")
    _secondary(ur, b'def outside():\n  popup("hello")\nend\n')
    _secondary(ur, b"def far():\n  movel(p[2.0, 0, 0.4, 3.14159, 0, 0], a=1, v=0.1)\nend\n")
    log = ur.log_path.read_text(errors="replace")
    assert "compile error, program not started: line 2: popup() is not in the URScript subset" in log
    assert "program far: runtime error, line 2: movel: target not reachable" in log
    assert "program outside started" not in log
    assert not ur.truth()["moving"]
