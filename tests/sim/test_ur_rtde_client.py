"""The simulated UR controller as ``ur_rtde`` (an independent client) sees it.

``ur_rtde`` is a test-only dependency: where it and the simulator disagree, the simulator
is wrong. It runs in a child process (tests/sim/ur_rtde_probe.py), so that a crash of the
client (it segfaults on some malformed set-up replies) fails this test, not the session.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from services.geometry import pose_to_matrix
from services.sim.process import SimProcess

pytest.importorskip("rtde_receive")
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def seen(tmp_path_factory):
    sim = SimProcess.start(seed=7, robot="ur", log_path=tmp_path_factory.mktemp("sim") / "sim.log",
                             timeout_s=60.0)  # a loaded machine starts it slowly
    try:
        host = sim.robot_endpoint["host"]
        assert sim.robot_endpoint == {"kind": "ur", "host": host, "rtde": 30004,
                                      "secondary": 30002, "dashboard": 29999}
        assert host.startswith("127.0.0.") and host != "127.0.0.1"
        p = subprocess.run([sys.executable, "-m", "tests.sim.ur_rtde_probe", host,
                            *map(str, sim.control_address)], capture_output=True, text=True,
                           timeout=60, cwd=ROOT)
    finally:
        sim.stop()
    assert p.returncode == 0, f"ur_rtde probe exited {p.returncode}:\n{p.stderr[-3000:]}"
    steps = {}
    for line in p.stdout.splitlines():
        d = json.loads(line)
        steps[d.pop("step")] = d
    assert "end" in steps, p.stdout
    return steps


def test_rtde_receive_reads_the_true_flange_pose(seen):
    s = seen["pose"]
    truth = pose_to_matrix(s["truth"])
    got = np.eye(4)
    got[:3, :3], _ = cv2.Rodrigues(np.array(s["rtde"][3:]))  # OpenCV's, not our codec
    got[:3, 3] = np.array(s["rtde"][:3]) * 1000.0
    assert np.allclose(got[:3, 3], truth[:3, 3], atol=0.01)
    assert np.allclose(got[:3, :3], truth[:3, :3], atol=1e-6)
    assert (s["robot_mode"], s["safety_mode"], s["runtime_state"]) == (7, 1, 1)


def test_the_dashboard_client_connects_and_reads_modes(seen):
    s = seen["dashboard"]
    assert s["connected"] and s["remote"] and s["robotmode"] == "Robotmode: RUNNING"
    assert s["version"].startswith("5.")


def test_a_protective_stop_shows_and_unlocks_only_after_its_lock(seen):
    s = seen["protective_stop"]
    assert s["safety_mode"] == 3 and s["protective"]
    assert s["dashboard"] == "Safetystatus: PROTECTIVE_STOP"
    if s["early_within_lock"]:  # on a starved machine the first try may come too late
        assert s["early_unlock"].startswith("refused: Unlock protective stop failure: "
                                            "Cannot unlock")
    assert s["after_unlock"] == 1


def test_an_emergency_stop_powers_the_arm_off_until_power_on_and_brake_release(seen):
    s = seen["emergency_stop"]
    assert (s["safety_mode"], s["robot_mode"], s["estopped"]) == (7, 3, True)
    assert s["dashboard"] == "Safetystatus: ROBOT_EMERGENCY_STOP"
    assert s["after_power_on"] == "Robotmode: IDLE"
    assert s["after_brake_release"] == ["Robotmode: RUNNING", 7, 1]


def test_power_off_brake_release_and_remote_control(seen):
    s = seen["power"]
    assert s["after_power_off"] == ["Robotmode: POWER_OFF", 3]
    assert s["after_brake_release"] == ["Robotmode: RUNNING", 7]
    assert s["remote_after_local"] is False
