"""The control port's commands and the SimProcess life cycle (the real child process)."""

from __future__ import annotations

import json
import socket

import numpy as np
import pytest

from services.sim.process import SimControlError, SimProcess, SimStartError


def _names(truth):
    return {o["name"]: o for o in truth["objects"]}


def test_truth_reports_the_cell(sim_cell):
    t = sim_cell.truth()
    assert t["flange"] == pytest.approx([450, 0, 400, 180, 0, 0], abs=1e-9)
    assert t["moving"] is False and t["tcp_mm"] == 140.0 and t["mode"] == "objects"
    assert np.array(t["mount"]).shape == (4, 4)
    assert t["intrinsics"]["fx"] == 812.0 and len(t["intrinsics"]["dist"]) == 5
    assert set(_names(t)) == {"yellow_clip", "white_clip", "blue_box", "red_card", "green_tag"}
    assert set(t["gripper"]) >= {"opening_mm", "force_n", "held", "state", "fault"}
    assert len(t["chessboard"]["corners_base"]) == 54 and t["chessboard"]["shown"] is False


def test_scene_place_remove_mode(sim):
    a = _names(sim.truth())
    sim.control("scene", seed=8)
    b = _names(sim.truth())
    assert a["yellow_clip"]["x"] != b["yellow_clip"]["x"]
    sim.control("scene", seed=7)
    assert _names(sim.truth()) == a  # deterministic in the seed
    sim.control("place", name="red_card", x=430.0, y=60.0, yaw_deg=45.0)
    card = _names(sim.truth())["red_card"]
    assert (card["x"], card["y"], card["yaw_deg"]) == (430.0, 60.0, 45.0)
    sim.control("remove", name="green_tag")
    assert "green_tag" not in _names(sim.truth())
    sim.control("mode", mode="calibration")
    t = sim.truth()
    assert t["mode"] == "calibration" and t["chessboard"]["shown"] is True


@pytest.mark.parametrize("cmd, kw, match", [
    ("dance", {}, "unknown cmd"),
    ("place", {"name": "ghost", "x": 1.0, "y": 2.0}, "ghost"),
    ("place", {"name": "red_card", "x": "far", "y": 2.0}, "'x' must be a finite number"),
    ("mode", {"mode": "disco"}, "mode must be one of"),
    ("teleport", {"pose": [0, 0, 500, 180, 0, 0]}, "dead zone"),
    ("teleport", {"pose": [1, 2]}, "'pose' must be a list"),
    ("robot_server", {"up": "yes"}, "'up' must be true or false"),
    ("robot_mute", {"mute": 1}, "'mute' must be true or false"),
    ("ur_fault", {"fault": "protective_stop"}, "not a Universal Robots controller"),
    ("gripper_mute", {"mute": None}, "'mute' must be true or false"),
    ("gripper_inject", {"hex": "zz"}, "not hexadecimal"),
    ("scene", {"seed": -3}, "'seed' must be >= 0"),
])
def test_bad_commands_are_refused_with_a_reason(sim, cmd, kw, match):
    with pytest.raises(SimControlError, match=match) as err:
        sim.control(cmd, **kw)
    assert err.value.reply["ok"] is False


def test_raw_lines_that_are_not_json(sim):
    with socket.create_connection(sim.control_address, timeout=5) as s:
        f = s.makefile("rb")
        s.sendall(b"not json\n[1, 2]\n{\"cmd\": \"ping\"}\n")
        replies = [json.loads(f.readline()) for _ in range(3)]
    assert [r["ok"] for r in replies] == [False, False, True]
    assert "not a JSON line" in replies[0]["error"] and "'cmd'" in replies[1]["error"]


def test_start_failure_reports_the_childs_stderr(tmp_path):
    with pytest.raises(SimStartError, match="not a loopback address"):
        SimProcess.start(seed=1, log_path=tmp_path / "sim.log", timeout_s=15.0,
                         extra_args=("--host", "192.0.2.1"))


def test_stop_is_clean_and_endpoints_are_given(tmp_path):
    sim = SimProcess.start(seed=3, log_path=tmp_path / "sim.log")
    try:
        assert sim.running and sim.gripper_port.startswith("/dev/pts/")
        assert sim.camera_url.startswith("http://127.0.0.1:") and sim.robot_address[0] == "127.0.0.1"
    finally:
        code = sim.stop()
    assert code == 0
    assert "cell stopped" in (tmp_path / "sim.log").read_text()
    with pytest.raises(SimControlError, match="exited"):
        sim.control("ping", timeout_s=1.0)


def test_cell_in_process_starts_and_stops_without_leaving_threads():
    """The Cell also runs inside a test process; stop() ends every thread it started."""
    from services.sim.cell import Cell

    with Cell(seed=2, fps=10.0) as cell:
        ep = cell.endpoints()
        with socket.create_connection(tuple(ep["robot"]), timeout=5) as s:
            s.sendall(b"1 PING\n")
            assert s.recv(100) == b"OK 1\n"
        assert cell.truth()["seed"] == 2
    # the suite's guard fails this test if a thread outlives stop()
