"""The console on the real simulated cell: live frames, jogging, gripping."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from PySide6 import QtCore

from app.composition import Console, resolve_endpoints
from services.geometry import CameraIntrinsics, Pose, pose_to_matrix
from services.settings import Settings, with_value


@pytest.fixture
def console(start_console):
    return start_console(with_value(Settings(), "camera.max_fps", 60.0))


def _wait_connected(qtbot, console):
    qtbot.waitUntil(lambda: console.robot.state == "connected"
                    and console.gripper.state == "connected", timeout=5000)
    qtbot.waitUntil(lambda: console.last_pose is not None, timeout=3000)


def _wait_still(qtbot, sim, timeout=15000):
    qtbot.waitUntil(lambda: not sim.truth()["moving"], timeout=timeout)


def test_console_receives_live_frames(qtbot, console):
    t0 = time.monotonic()
    qtbot.waitUntil(lambda: console.frames_received >= 20, timeout=2000)
    elapsed = time.monotonic() - t0
    assert console.window.indicators["camera"].state == "connected"
    assert console.pane.image_item.image.shape == (480, 640, 3)
    print(f"20 frames {elapsed:.2f} s after start")


def _project(truth, p_base):
    intr = truth["intrinsics"]
    k = CameraIntrinsics(intr["fx"], intr["fy"], intr["cx"], intr["cy"])
    t_base_cam = pose_to_matrix(Pose(*truth["flange"])) @ np.array(truth["mount"])
    t_cam_base = np.linalg.inv(t_base_cam)
    pc = t_cam_base[:3, :3] @ np.asarray(p_base, float) + t_cam_base[:3, 3]
    return np.array([k.fx * pc[0] / pc[2] + k.cx, k.fy * pc[1] / pc[2] + k.cy])


def _grey_after(qtbot, console, t_after):
    """The first frame captured after ``t_after`` (monotonic), as float grey."""
    qtbot.waitUntil(lambda: (f := console.latest()) is not None and f.timestamp > t_after,
                    timeout=3000)
    img = console.latest().image
    return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float32)


def test_jog_plus_x_moves_robot_and_frames_shift_as_the_camera_model_predicts(qtbot, console,
                                                                           sim_cell):
    _wait_connected(qtbot, console)
    _wait_still(qtbot, sim_cell)
    before = sim_cell.truth()
    g0 = _grey_after(qtbot, console, time.monotonic() + 0.2)
    console.jog.step.setValue(10.0)
    qtbot.mouseClick(console.jog.buttons["jog_plus_x"], QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: sim_cell.truth()["flange"][0] > before["flange"][0] + 9.9,
                    timeout=5000)
    _wait_still(qtbot, sim_cell)
    after = sim_cell.truth()
    assert after["flange"][0] == pytest.approx(before["flange"][0] + 10.0, abs=0.05)
    assert after["flange"][1] == pytest.approx(before["flange"][1], abs=0.05)
    g1 = _grey_after(qtbot, console, time.monotonic() + 0.2)

    # predicted image motion of the table points: project a point on the table top
    # near the image centre before and after the move
    obj = next(o for o in before["objects"] if o["name"] == "yellow_clip")
    p = [obj["x"], obj["y"], obj["z"] + obj["height_mm"]]
    predicted = _project(after, p) - _project(before, p)
    win = cv2.createHanningWindow(g0.shape[::-1], cv2.CV_32F)
    (dx, dy), _ = cv2.phaseCorrelate(g0, g1, win)
    measured = np.array([dx, dy])
    assert np.linalg.norm(predicted) > 10.0, "a 10 mm jog should move the image visibly"
    assert np.linalg.norm(measured - predicted) < 2.5, (measured, predicted)


def _go_over(qtbot, console, sim, obj, *, above_mm):
    """Put the finger tips ``above_mm`` over the object's grip height, fingers across it."""
    tcp = sim.truth()["tcp_mm"]
    grip_z = obj["z"] + obj["height_mm"] - 6.0
    # fingers close along the flange x axis: turn it across the object's short side
    target = Pose(obj["x"], obj["y"], grip_z + tcp + above_mm, 180.0, 0.0,
                  -obj["yaw_deg"])
    cmd = console.robot.move_linear(target, 200.0)
    with qtbot.waitSignal(cmd.done, timeout=15000):
        pass
    _wait_still(qtbot, sim)


def test_close_over_an_object_holds_it_and_open_drops_it(qtbot, console, sim_cell):
    _wait_connected(qtbot, console)
    _wait_still(qtbot, sim_cell)
    obj = next(o for o in sim_cell.truth()["objects"] if o["name"] == "red_card"
               or o["name"] == "yellow_clip")
    _go_over(qtbot, console, sim_cell, obj, above_mm=40.0)
    _go_over(qtbot, console, sim_cell, obj, above_mm=0.0)
    console.jog.force.setValue(10.0)
    qtbot.mouseClick(console.jog.close_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: sim_cell.truth()["gripper"]["state"] == "HOLDING", timeout=6000)
    qtbot.waitUntil(lambda: "holding" in console.jog.gripper_label.text(), timeout=3000)
    held = next(o for o in sim_cell.truth()["objects"] if o["name"] == obj["name"])
    assert held["held"]

    _go_over(qtbot, console, sim_cell, obj, above_mm=50.0)
    lifted = next(o for o in sim_cell.truth()["objects"] if o["name"] == obj["name"])
    assert lifted["z"] > 40.0, "a held object moves with the flange"
    qtbot.mouseClick(console.jog.open_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: not next(o for o in sim_cell.truth()["objects"]
                                     if o["name"] == obj["name"])["held"], timeout=6000)
    dropped = next(o for o in sim_cell.truth()["objects"] if o["name"] == obj["name"])
    assert dropped["z"] == pytest.approx(0.0, abs=0.5)
    assert abs(dropped["x"] - obj["x"]) < 5 and abs(dropped["y"] - obj["y"]) < 5
    qtbot.waitUntil(lambda: "empty" in console.jog.gripper_label.text()
                    or "open" in console.jog.gripper_label.text(), timeout=3000)


def test_close_over_nothing_reports_empty(qtbot, console, sim_cell):
    _wait_connected(qtbot, console)
    _wait_still(qtbot, sim_cell)
    qtbot.mouseClick(console.jog.close_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: sim_cell.truth()["gripper"]["state"] == "EMPTY", timeout=6000)
    qtbot.waitUntil(lambda: "empty" in console.jog.gripper_label.text(), timeout=3000)


def test_unreachable_robot_and_missing_gripper_are_reported_and_console_stays_up(qtbot, tmp_path):
    s = Settings()
    s = with_value(s, "camera.source", str(tmp_path / "no-such-folder"))
    s = with_value(s, "robot.port", 1)  # nothing listens on port 1
    s = with_value(s, "gripper.port", str(tmp_path / "ttyNOPE"))
    c = Console(s, resolve_endpoints(s, None))
    qtbot.addWidget(c.window)
    c.window.show()
    c.start()
    try:
        qtbot.waitUntil(lambda: c.window.indicators["camera"].state == "error", timeout=3000)
        # each failure is named in the log (retries are warnings), the console stays up
        qtbot.waitUntil(lambda: any("robot" in m and "127.0.0.1:1" in m
                                    for m in c.log_pane.messages()), timeout=5000)
        qtbot.waitUntil(lambda: any("ttyNOPE" in m for m in c.log_pane.messages()),
                        timeout=5000)
        assert "no-such-folder" in c.window.indicators["camera"].detail
        assert c.window.isVisible()
    finally:
        c.shutdown()


def test_a_device_that_never_answers_is_not_shown_connected_and_says_why(qtbot, start_console,
                                                                         sim_cell):
    # the simulated controller and gripper keep their connections open and say nothing
    # (a controller still booting, a gripper without power behind its serial adapter)
    sim_cell.control("robot_mute", mute=True)
    sim_cell.control("gripper_mute", mute=True)
    s = with_value(with_value(Settings(), "robot.command_timeout_s", 0.5),
                   "gripper.command_timeout_s", 0.5)
    c = start_console(s)
    ind = c.window.indicators
    seen = {"robot": set(), "gripper": set()}

    def _watch():
        for name in seen:
            seen[name].add(ind[name].state)
        return ("no controller answered" in ind["robot"].detail
                and "no gripper answered" in ind["gripper"].detail)

    qtbot.waitUntil(_watch, timeout=8000)
    assert "connected" not in seen["robot"] | seen["gripper"], seen
    assert "is it powered and connected?" in ind["gripper"].detail
    assert ind["robot"].detail.startswith(f"{c.endpoints.robot[0]}:{c.endpoints.robot[1]}")
    sim_cell.control("robot_mute", mute=False)
    sim_cell.control("gripper_mute", mute=False)
    qtbot.waitUntil(lambda: ind["robot"].state == "connected"
                    and ind["gripper"].state == "connected", timeout=10000)
    assert "last attempt" not in ind["robot"].detail + ind["gripper"].detail
