"""Issue 3 on the real simulated cell, through the console as an operator uses it:
drag a box around the yellow clip on the live camera pane, name it, save it; the model
is on disk, and the yellow clip (turned to a new angle) is identified in the following
frames, at its true position, while the white clip (same print, other colour) is not."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest
from PySide6 import QtCore, QtWidgets

from app.composition import Console, resolve_endpoints
from services.geometry import Pose, pose_to_matrix
from services.paths import library_dir
from services.settings import Settings, with_value
from services.vision.identify import Identifier
from services.vision.models import ModelLibrary
from tests.widgets.helpers import mouse_drag

CENTRE_TOL_PX = 3.0


@pytest.fixture
def console(start_console):
    return start_console(with_value(Settings(), "camera.max_fps", 60.0))


def _project(truth, p_base) -> np.ndarray:
    """Pixel of a base-frame point as the simulated camera sees it (with distortion)."""
    intr = truth["intrinsics"]
    k = np.array([[intr["fx"], 0, intr["cx"]], [0, intr["fy"], intr["cy"]], [0, 0, 1.0]])
    t_cam_base = np.linalg.inv(pose_to_matrix(Pose(*truth["flange"])) @ np.array(truth["mount"]))
    uv, _ = cv2.projectPoints(np.asarray(p_base, float).reshape(1, 1, 3),
                              cv2.Rodrigues(t_cam_base[:3, :3])[0], t_cam_base[:3, 3], k,
                              np.array(intr["dist"], float))
    return uv.reshape(2)


def _top_face(truth, name) -> tuple[np.ndarray, np.ndarray]:
    """(4, 2) pixels of an object's top-face corners and (2,) of its centre."""
    o = next(o for o in truth["objects"] if o["name"] == name)
    yaw = np.radians(o["yaw_deg"])
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    hw, hl, top = o["width_mm"] / 2, o["length_mm"] / 2, o["z"] + o["height_mm"]
    corners = [rot @ np.array(c) + (o["x"], o["y"]) for c in
               ((-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl))]
    px = np.array([_project(truth, [*c, top]) for c in corners])
    return px, _project(truth, [o["x"], o["y"], top])


def _x_axis_angle(truth, name) -> float:
    """Image direction (deg, from image x towards image y) of an object's x axis."""
    o = next(o for o in truth["objects"] if o["name"] == name)
    yaw, top = np.radians(o["yaw_deg"]), o["z"] + o["height_mm"]
    a = _project(truth, [o["x"], o["y"], top])
    b = _project(truth, [o["x"] + 10 * np.cos(yaw), o["y"] + 10 * np.sin(yaw), top])
    return float(np.degrees(np.arctan2(*(b - a)[::-1])) % 360.0)


def _frame_after(qtbot, console, t_after: float):
    qtbot.waitUntil(lambda: (f := console.latest()) is not None and f.timestamp > t_after,
                    timeout=5000)


def test_teach_by_dragging_then_the_yellow_clip_is_identified_and_the_white_is_not(
        qtbot, console, sim_cell):
    pane, vision = console.pane, console.vision
    qtbot.waitUntil(lambda: console.frames_received >= 3, timeout=5000)
    # The operator lays the clip square to the camera to teach it.
    sim_cell.control("place", name="yellow_clip", x=470.0, y=50.0, yaw_deg=0.0)
    t_placed = time.monotonic()
    _frame_after(qtbot, console, t_placed + 0.3)
    qtbot.waitUntil(lambda: console.frames_received >= 3 and pane.last_frame is not None
                    and console.latest_frame.timestamp > t_placed + 0.3, timeout=5000)

    truth = sim_cell.truth()
    taught_axis = _x_axis_angle(truth, "yellow_clip")
    face, _ = _top_face(truth, "yellow_clip")
    x0, y0 = np.ceil(face.min(0) + 3.0)    # 3 px inside the printed face's edges
    x1, y1 = np.floor(face.max(0) - 3.0)
    assert x1 - x0 > 60 and y1 - y0 > 30, "the clip is in view, square to the image"

    qtbot.mouseClick(pane.teach_button, QtCore.Qt.MouseButton.LeftButton)
    assert pane.view_box.teach_mode
    with qtbot.waitSignal(pane.roi_selected, timeout=3000) as sig:
        mouse_drag(qtbot, pane.view.viewport(), pane.image_to_widget(x0, y0),
                   pane.image_to_widget(x1, y1))
    rx, ry, rw, rh = sig.args[0]
    assert abs(rx - x0) <= 2 and abs(ry - y0) <= 2 and abs(rw - (x1 - x0)) <= 3
    qtbot.waitUntil(lambda: vision.teach_dialog is not None and vision.teach_dialog.isVisible(),
                    timeout=3000)
    dlg = vision.teach_dialog
    assert dlg.preview.enough_keypoints
    assert f"{len(dlg.preview.keypoints)} keypoints" in dlg.count_label.text()
    qtbot.keyClicks(dlg.name_edit, "yellow clip")
    qtbot.mouseClick(dlg.save_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: vision.teach_dialog is None, timeout=3000)
    assert not pane.view_box.teach_mode
    assert [m.name for m in vision.library_widget.models] == ["yellow clip"]

    # On disk: a fresh library over the same folder reads the model back.
    folder = library_dir(console.settings.vision.library_dir)
    models, problems = ModelLibrary(folder).load()
    assert problems == [] and [m.name for m in models] == ["yellow clip"]
    assert (folder / "yellow_clip" / "crop.png").is_file()
    fresh = models[0]
    assert fresh.roi == (rx, ry, rw, rh)

    # Turn the clip to a new angle; the live console finds it in the following frames.
    sim_cell.control("place", name="yellow_clip", x=470.0, y=50.0, yaw_deg=30.0)
    t_moved = time.monotonic()
    truth = sim_cell.truth()
    _, yellow_px = _top_face(truth, "yellow_clip")
    _, white_px = _top_face(truth, "white_clip")
    assert 0 < white_px[0] < 640 and 0 < white_px[1] < 480, "the white clip is in view"

    def live_found():
        r = vision.latest_result
        return (r is not None and r.frame.timestamp > t_moved + 0.3
                and any(d.accepted for d in r.identification.detections))
    qtbot.waitUntil(live_found, timeout=10000)
    result = vision.latest_result
    accepted = result.identification.accepted
    assert len(accepted) == 1, [d.detail for d in result.identification.detections]
    d = accepted[0]
    assert d.model_name == "yellow clip"
    assert np.hypot(*(d.centre - yellow_px)) < CENTRE_TOL_PX, (d.centre, yellow_px)
    # the angle is the turn of the crop's x axis: the clip's turn as the camera sees it
    want = (_x_axis_angle(truth, "yellow_clip") - taught_axis) % 360.0
    assert abs((d.angle_deg - want + 180.0) % 360.0 - 180.0) < 3.0, (d.angle_deg, want)
    near_white = [x for x in result.identification.detections
                  if x.centre is not None and np.hypot(*(x.centre - white_px)) < 10]
    assert near_white and not any(x.accepted for x in near_white), \
        "the white clip matches the print but is rejected for its colour"
    assert near_white[0].reason.value == "wrong colour"
    # the overlays show it: a red outline for the white clip; the accepted yellow clip is
    # tracked on every frame, a green outline with its label, near the true centre
    assert any(not x.accepted for x in vision.outlines.shown)
    assert not any(x.accepted for x in vision.outlines.shown)
    qtbot.waitUntil(lambda: any(t.model_name == "yellow clip" for t in vision.tracks.shown),
                    timeout=3000)
    (track,) = vision.tracks.shown
    assert np.hypot(*(track.centre - yellow_px)) < CENTRE_TOL_PX, (track.centre, yellow_px)
    head = "yellow clip ✓ verified" if track.verified else "yellow clip ↝ tracked"
    assert any(lb.toPlainText().startswith(head) for lb in vision.tracks.labels
               if lb.isVisible())

    # The model as read back from disk identifies the same frame the same way.
    again = Identifier([fresh], detector=vision.detector).identify(result.frame.image)
    assert len(again.accepted) == 1
    assert np.hypot(*(again.accepted[0].centre - yellow_px)) < CENTRE_TOL_PX
    print(f"\nvision {vision.worker.rate_hz:.1f} Hz, last identification "
          f"{result.elapsed_ms:.0f} ms; camera pane {getattr(pane, 'fps', 0.0):.1f} fps; "
          f"centre error {np.hypot(*(d.centre - yellow_px)):.2f} px, angle {d.angle_deg:.1f} "
          f"(true {want:.1f}) deg, "
          f"{d.inliers} inliers, colour {d.colour_score:.0f}; white: {near_white[0].detail}")


# --- the wiring on a recorded frame (no simulator process: fast and deterministic) -----

def _recorded_scene(folder):
    """One rendered frame of the cell, the yellow clip square to the camera, saved as a
    PNG; returns the box 3 px inside the clip's top face."""
    from services.sim.render import Renderer, project_point
    from services.sim.world import World, default_intrinsics, home_camera_pose

    intr, t_cam = default_intrinsics(), home_camera_pose()
    world = World.random(7)
    world.place("yellow_clip", 470.0, 50.0, 0.0)
    clip = world.get("yellow_clip")
    t = world.object_matrix(clip)
    hw, hl = clip.width_mm / 2, clip.length_mm / 2
    face = np.array([project_point(intr, t_cam, t[:3, :3] @ np.array([x, y, clip.height_mm])
                                   + t[:3, 3])
                     for x, y in ((-hw, -hl), (hw, -hl), (hw, hl), (-hw, hl))])
    folder.mkdir()
    cv2.imwrite(str(folder / "frame.png"), Renderer(intr, rng=5).render(world, t_cam))
    x0, y0 = np.ceil(face.min(0) + 3.0)
    x1, y1 = np.floor(face.max(0) - 3.0)
    return int(x0), int(y0), int(x1), int(y1)


@pytest.fixture
def recorded(qtbot, tmp_path):
    box = _recorded_scene(tmp_path / "frames")
    s = with_value(Settings(), "camera.source", str(tmp_path / "frames"))
    s = with_value(s, "robot.port", 1)
    s = with_value(s, "gripper.port", str(tmp_path / "no-gripper"))
    c = Console(s, resolve_endpoints(s, None))
    qtbot.addWidget(c.window)
    c.window.show()
    c.start()
    qtbot.waitUntil(lambda: c.pane.last_frame is not None, timeout=5000)
    yield c, box
    c.shutdown()


def _drag(qtbot, pane, box):
    x0, y0, x1, y1 = box
    mouse_drag(qtbot, pane.view.viewport(), pane.image_to_widget(x0, y0),
               pane.image_to_widget(x1, y1))


def _next_result(qtbot, vision, pred=lambda r: True, timeout=8000):
    n = vision.results_received
    qtbot.waitUntil(lambda: vision.results_received > n and pred(vision.latest_result),
                    timeout=timeout)
    return vision.latest_result


def test_toggles_reteach_and_threshold_edits_reach_the_worker(qtbot, recorded):
    console, box = recorded
    vision, pane, lw = console.vision, console.pane, console.vision.library_widget
    names = [a.text() for a in console.window.view_menu.actions()]
    assert names[-4:] == ["Keypoints", "Outlines", "Heat map", "Matches"]
    assert pane.overlay_bar.count() >= 4
    assert any("library" in m for m in console.log_pane.messages("info"))

    # without a model: keypoints are drawn, nothing is identified
    r = _next_result(qtbot, vision)
    assert r.identification.detections == () and vision.keypoints.count > 50
    kp_item, outline_item = vision.keypoints.item, vision.outlines.accepted_item

    # Teach new… from the library panel, then a drag on the pane
    qtbot.mouseClick(lw.teach_button, QtCore.Qt.MouseButton.LeftButton)
    assert pane.view_box.teach_mode
    _drag(qtbot, pane, box)
    qtbot.waitUntil(lambda: vision.teach_dialog is not None, timeout=3000)
    qtbot.keyClicks(vision.teach_dialog.name_edit, "yellow clip")
    qtbot.mouseClick(vision.teach_dialog.save_button, QtCore.Qt.MouseButton.LeftButton)
    r = _next_result(qtbot, vision, lambda r: bool(r.identification.accepted))
    assert "seen ✓" in lw.list.item(0).text()
    assert vision.match_view.detection is not None and vision.match_view.detection.accepted
    for _ in range(3):
        _next_result(qtbot, vision)
    assert vision.keypoints.item is kp_item and vision.outlines.accepted_item is outline_item

    # heat map on: the worker returns back projections and the second image shows them
    assert not vision.heat_map.item.isVisible()
    pane.findChild(QtWidgets.QToolButton, "overlay_heat_map").click()
    r = _next_result(qtbot, vision, lambda r: bool(r.identification.back_projections))
    qtbot.waitUntil(lambda: vision.heat_map.item.isVisible(), timeout=3000)
    assert vision.heat_map.item.image.shape == (480, 640)
    # Matches off hides the tab; on shows it again
    tabs = console.window.bottom_tabs
    vision.toggles["matches"].setChecked(False)
    assert not tabs.isTabVisible(tabs.indexOf(vision.match_view))
    vision.toggles["matches"].setChecked(True)
    assert tabs.isTabVisible(tabs.indexOf(vision.match_view))

    # a threshold edit reaches the worker: min colour 255 rejects the clip for its colour
    lw.min_colour.setValue(255)
    qtbot.mouseClick(lw.apply_button, QtCore.Qt.MouseButton.LeftButton)
    r = _next_result(qtbot, vision, lambda r: r.models[0].thresholds.min_colour_score == 255)
    assert not r.identification.accepted
    assert any(d.reason is not None and d.reason.value == "wrong colour"
               for d in r.identification.detections)
    assert any(not d.accepted for d in vision.outlines.shown)

    # re-teach: the next drag replaces the crop; name and thresholds stay
    x0, y0, x1, y1 = box
    smaller = (x0 + 10, y0 + 5, x1 - 10, y1 - 5)
    qtbot.mouseClick(lw.reteach_button, QtCore.Qt.MouseButton.LeftButton)
    assert pane.view_box.teach_mode
    _drag(qtbot, pane, smaller)
    qtbot.waitUntil(lambda: vision.teach_dialog is not None, timeout=3000)
    dlg = vision.teach_dialog
    assert dlg.reteach is not None and dlg.name_edit.text() == "yellow clip"
    qtbot.mouseClick(dlg.save_button, QtCore.Qt.MouseButton.LeftButton)
    qtbot.waitUntil(lambda: vision.teach_dialog is None, timeout=3000)
    stored = ModelLibrary(library_dir(console.settings.vision.library_dir)).get("yellow clip")
    assert abs(stored.roi[2] - (smaller[2] - smaller[0])) <= 3
    assert stored.thresholds.min_colour_score == 255
    assert len(lw.models) == 1
