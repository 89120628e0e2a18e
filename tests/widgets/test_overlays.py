"""Overlays on the camera pane are made once and updated in place, and draw what
identification found; the match view puts the crop beside the frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from PySide6 import QtWidgets

from services.vision.features import DetectorSettings
from services.vision.identify import Identifier
from services.vision.models import teach
from services.vision_worker import VisionResult
from tests.widgets.test_teach_dialog import PATCH, scene
from widgets.camera_pane import CameraPane
from widgets.overlays import (
    DetectionOverlay,
    HeatMapOverlay,
    KeypointOverlay,
    MatchView,
    add_toggle,
    detection_label,
)

SURF = DetectorSettings.of("SURF")


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    timestamp: float
    seq: int
    source: str = "test"


def _results(n=3):
    """VisionResults of frames where the taught patch moves by 7 px each time, plus a
    second patch of the same print in another colour (the 'white clip')."""
    base = scene()
    model = teach(base, PATCH, name="patch", detector=SURF)
    idf = Identifier([model], detector=SURF)
    out = []
    for i in range(n):
        img = np.full_like(base, (70, 72, 75))
        x0 = 200 + 7 * i
        img[100:220, x0:x0 + 160] = base[100:220, 200:360]
        grey = base[100:220, 200:360].mean(axis=2, keepdims=True)
        img[280:400, 400:560] = np.repeat(grey, 3, axis=2).astype(np.uint8)  # same print, grey
        ident = idf.identify(img, back_projections=True)
        out.append(VisionResult(Frame(img, float(i), i), ident, 1.0, (model,)))
    return out


def _pane(qtbot):
    pane = CameraPane()
    qtbot.addWidget(pane)
    pane.resize(800, 640)
    pane.show()
    return pane


def test_overlays_are_updated_in_place(qtbot):
    pane = _pane(qtbot)
    items_before = list(pane.view_box.childGroup.childItems())
    kp, det, heat = KeypointOverlay(pane.view_box), DetectionOverlay(pane.view_box), \
        HeatMapOverlay(pane.view_box)
    made = [kp.item, det.accepted_item, det.rejected_item, *det.labels, heat.item, heat.legend]
    n_items = len(pane.view_box.childGroup.childItems())
    assert not heat.item.isVisible(), "no heat map before there is a back projection"
    assert n_items == len(items_before) + len(made)
    results = _results(3)
    for r in results:
        pane.set_frame(r.frame.image)
        for o in (kp, det, heat):
            o.update(r.identification)
        qtbot.wait(5)
    assert [kp.item, det.accepted_item, det.rejected_item, *det.labels, heat.item,
            heat.legend] == made
    assert len(pane.view_box.childGroup.childItems()) == n_items, "nothing added per result"

    last = results[-1].identification
    # keypoints: one circle per frame keypoint, at the keypoint (+0.5: pixel centres)
    xs, ys = kp.item.getData()
    assert len(xs) == len(last.frame_features) > 50
    np.testing.assert_allclose(xs, last.frame_features.points[:, 0] + 0.5)
    # the patch is accepted (green) where it moved to; the grey one rejected for colour
    acc = [d for d in det.shown if d.accepted]
    rej = [d for d in det.shown if not d.accepted]
    assert len(acc) == 1 and abs(acc[0].centre[0] - (214 + 79.5)) < 2
    assert any(d.reason.value == "wrong colour" for d in rej)
    ax, _ = det.accepted_item.getData()
    assert np.nanmax(ax) > 214 + 150 and np.nanmin(ax) < 214 + 10
    visible = [lb for lb in det.labels if lb.isVisible()]
    assert len(visible) == len(det.shown)
    assert "patch ✓" in visible[0].toPlainText() and "inliers" in visible[0].toPlainText()
    assert any("wrong colour" in lb.toPlainText() for lb in visible)
    # heat map: the back projection, bright on the yellow patch, dark on the grey one
    img = heat.item.image
    assert img.shape == (480, 640) and heat.item.isVisible()
    assert img[150:170, 260:300].mean() > 100 > img[320:360, 460:500].mean()
    assert heat.item.opacity() < 1.0 and heat.item.lut is not None
    # its legend says what it shows and what the colour decision uses beyond it
    assert heat.legend.isVisible() and "16 × 16" in heat.legend.toPlainText() \
        and "achromatic" in heat.legend.toPlainText()

    # toggled off: hidden, and a later clear empties them
    for o in (kp, det, heat):
        o.set_visible(False)
    assert not kp.item.isVisible() and not det.accepted_item.isVisible()
    assert not any(lb.isVisible() for lb in det.labels) and not heat.item.isVisible()


def test_fewer_detections_hide_the_spare_labels(qtbot):
    pane = _pane(qtbot)
    det = DetectionOverlay(pane.view_box)
    r = _results(1)[0]
    det.update(r.identification)
    n = sum(lb.isVisible() for lb in det.labels)
    assert n >= 2
    det.update(r.identification.__class__((), r.identification.frame_features,
                                          r.identification.frame_shape, "SURF",
                                          r.identification.timings))
    assert not any(lb.isVisible() for lb in det.labels)
    x, _ = det.accepted_item.getData()
    assert x is None or len(x) == 0


def test_match_view_draws_crop_beside_frame_with_inlier_and_outlier_lines(qtbot):
    view = MatchView()
    qtbot.addWidget(view)
    view.resize(900, 400)
    view.show()
    items = (view.model_item, view.frame_item, view.inlier_lines, view.outlier_lines)
    results = _results(3)
    for r in results:
        view.update_result(r)
    assert (view.model_item, view.frame_item, view.inlier_lines, view.outlier_lines) == items
    d = view.detection
    assert d is not None and d.accepted and d.model_name == "patch"
    assert view.model_item.image.shape == (120, 160, 3)
    assert view.frame_item.image.shape == (480, 640, 3)
    x0 = 160 + view.gap_px
    assert view.frame_item.pos().x() == x0
    xi, yi = view.inlier_lines.getData()
    assert len(xi) == 2 * d.inliers
    # each inlier line starts on the crop and ends on the frame, at the matched points
    assert np.all(xi[0::2] < 160) and np.all(xi[1::2] >= x0)
    mp = d.model_points[d.inlier_mask]
    fp = d.frame_points[d.inlier_mask]
    np.testing.assert_allclose(xi[0::2], mp[:, 0] + 0.5)
    np.testing.assert_allclose(xi[1::2], fp[:, 0] + 0.5 + x0)
    xo, _ = view.outlier_lines.getData()
    assert len(xo) == 2 * (d.n_matches - d.inliers)
    assert "inliers" in view.caption.text() and "accepted" in view.caption.text()


def test_toggle_is_one_action_in_the_bar_and_the_menu(qtbot):
    w = QtWidgets.QWidget()
    qtbot.addWidget(w)
    bar = QtWidgets.QHBoxLayout(w)
    menu = QtWidgets.QMenu(w)
    act = add_toggle(bar, menu, "Heat map", checked=False)
    button = w.findChild(QtWidgets.QToolButton, "overlay_heat_map")
    assert act in menu.actions() and button.defaultAction() is act
    button.click()
    assert act.isChecked() and button.isChecked()
    act.setChecked(False)
    assert not button.isChecked()


def test_label_text_names_the_scores_and_the_reason():
    r = _results(1)[0]
    acc = r.identification.accepted[0]
    text = detection_label(acc)
    assert text.startswith("patch ✓") and f"{acc.inliers} inliers" in text
    assert f"colour {acc.colour_score:.0f}" in text and f"{acc.angle_deg:.1f}°" in text
    rej = next(d for d in r.identification.rejected if d.reason.value == "wrong colour")
    assert "✗ wrong colour" in detection_label(rej)


def test_tracked_and_verified_outlines_look_different_and_the_readout_follows(qtbot):
    from PySide6 import QtCore

    from services.vision.tracking import TrackedDetection, TrackedFrame
    from widgets.overlays import TrackOverlay
    from widgets.xyz_readout import XyzReadout

    pane = CameraPane()
    qtbot.addWidget(pane)
    overlay = TrackOverlay(pane.view_box)
    corners = np.array([[100.0, 100], [160, 100], [160, 130], [100, 130]])

    def track(i, state, dx):
        return TrackedDetection(f"m{i}", i, state, 5, corners + (dx, 0),
                                np.array([130.0 + dx, 115.0]), 12.5, np.eye(3), 33, 2, 0.9)

    tf = TrackedFrame(5, 1.0, (track(1, "verified", 0), track(2, "tracked", 200)))
    overlay.update(tf)
    solid, dashed = overlay.verified_item, overlay.tracked_item
    assert solid.opts["pen"].style() == QtCore.Qt.PenStyle.SolidLine
    assert dashed.opts["pen"].style() == QtCore.Qt.PenStyle.DashLine
    assert solid.opts["pen"].color() != dashed.opts["pen"].color()
    xs, _ = solid.getData()
    assert np.nanmin(xs) == 100.5 and np.nanmax(xs) < 300   # only the verified one
    xd, _ = dashed.getData()
    assert np.nanmin(xd) == 300.5
    texts = [lab.textItem.toPlainText() for lab in overlay.labels[:2]]
    assert texts[0].startswith("m1 ✓ verified 100 ms ago") and "↝ tracked" in texts[1]
    assert not overlay.labels[2].isVisible()
    readout = XyzReadout()
    qtbot.addWidget(readout)
    readout.show_image_positions(tf)
    assert readout.image_positions.text().splitlines() == [
        "image: m1 (130.0, 115.0) px · 12.5° · verified",
        "image: m2 (330.0, 115.0) px · 12.5° · tracked"]
    readout.show_image_positions(TrackedFrame(6, 1.04, ()))
    assert readout.image_positions.text() == "image: no object tracked"
