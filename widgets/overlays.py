"""Identification overlays on the camera pane, and the side-by-side match view.

Every overlay is a set of pyqtgraph items made once and updated with
``setData``/``setPos``/``setImage`` (pyqtgraph's performance notes): nothing is created
per frame.

- :class:`KeypointOverlay`: the frame's keypoints as small circles (one scatter item).
- :class:`DetectionOverlay`: outline, centre cross, direction of the model's x axis and a
  label with name, inliers, colour score and angle, green when accepted, red with the
  reason when rejected (the paper's Fig. 7).
- :class:`TrackOverlay`: the tracked objects at camera rate (outline, centre cross,
  angle and a label): a solid green outline while the newest identification agrees
  (verified), a dashed amber one while only the optical flow follows it (tracked).
- :class:`HeatMapOverlay`: the back projection of the selected model (or the strongest
  of all models) as a colour-mapped, translucent image over the frame.
- :class:`MatchView`: the model crop beside the frame with lines between the matched
  points, inliers green, outliers red (the paper's Fig. 6).

OpenCV puts pixel centres at integer coordinates; the image item's pixel (i, j) covers
[j, j + 1] x [i, i + 1], so every drawn point is shifted by half a pixel.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

from services.vision.results import Detection, Identification

__all__ = ["KeypointOverlay", "DetectionOverlay", "TrackOverlay", "HeatMapOverlay", "MatchView",
           "add_toggle", "best_detection", "detection_label"]

_GREEN = (40, 230, 90)
_RED = (255, 70, 60)
_AMBER = (255, 190, 40)
_NAN2 = np.array([[np.nan, np.nan]])


def add_toggle(bar: QtWidgets.QBoxLayout, menu: QtWidgets.QMenu, text: str, *,
               checked: bool = True, tooltip: str = "") -> QtGui.QAction:
    """One checkable action, shown both as a tool button in ``bar`` and in ``menu``."""
    action = QtGui.QAction(text, menu)
    action.setCheckable(True)
    action.setChecked(checked)
    action.setToolTip(tooltip or text)
    menu.addAction(action)
    button = QtWidgets.QToolButton()
    button.setDefaultAction(action)
    button.setObjectName(f"overlay_{text.lower().replace(' ', '_')}")
    bar.addWidget(button)
    return action


def best_detection(ident: Identification, name: str | None = None) -> Detection | None:
    """The detection to show for a model (or any): accepted first, then most inliers."""
    dets = [d for d in ident.detections if name in (None, "") or d.model_name == name]
    if not dets:
        return None
    return max(dets, key=lambda d: (d.accepted, d.inliers, -d.instance))


def detection_label(d: Detection) -> str:
    """The overlay text of a detection (name, inliers, colour score, angle or reason)."""
    colour = "–" if d.colour_score is None else f"{d.colour_score:.0f}"
    head = f"{d.model_name} ✓" if d.accepted else f"{d.model_name} ✗ {d.reason.value}"
    angle = "" if d.angle_deg is None else f" · {d.angle_deg:.1f}°"
    how = f"{d.inliers} inliers" if d.method == "features" else \
        f"shape {d.shape_score or 0.0:.2f}"
    return f"{head}\n{how} · colour {colour}{angle}"


#: The heat map's legend: what it shows, and what the colour decision uses beyond it.
HEAT_MAP_LEGEND = ("heat map: the paper's 16 × 16 hue–saturation back projection; the colour "
                   "decision also has an achromatic bin and corrects the frame to the "
                   "teaching light")


class KeypointOverlay:
    """The frame's keypoints as small circles: one :class:`pg.ScatterPlotItem`."""

    def __init__(self, view_box: pg.ViewBox) -> None:
        self.item = pg.ScatterPlotItem(size=7, symbol="o", pxMode=True,
                                       pen=pg.mkPen(0, 255, 200, 170, width=1), brush=None)
        self.item.setZValue(20)
        view_box.addItem(self.item, ignoreBounds=True)
        self.count = 0

    def update(self, ident: Identification) -> None:
        pts = np.asarray(ident.frame_features.points, dtype=float).reshape(-1, 2) + 0.5
        self.item.setData(pos=pts)
        self.count = len(pts)

    def clear(self) -> None:
        self.item.setData(pos=np.zeros((0, 2)))
        self.count = 0

    def set_visible(self, on: bool) -> None:
        self.item.setVisible(on)


class _Outlines:
    """Outline curves, one per pen, and a pool of labels: made once, updated in place."""

    def __init__(self, view_box: pg.ViewBox, pens, *, z: int, max_labels: int,
                 cross_px: float) -> None:
        self.cross_px = float(cross_px)
        self.curves = [pg.PlotCurveItem(pen=pen, connect="finite") for pen in pens]
        for item in self.curves:
            item.setZValue(z)
            view_box.addItem(item, ignoreBounds=True)
        self.labels: list[pg.TextItem] = []
        for _ in range(int(max_labels)):
            label = pg.TextItem("", anchor=(0.0, 1.0), fill=pg.mkBrush(0, 0, 0, 160))
            label.setZValue(z + 1)
            label.hide()
            view_box.addItem(label, ignoreBounds=True)
            self.labels.append(label)
        self.shown: list | tuple = []

    def _draw(self, groups, labelled) -> None:
        """``groups``: the things each curve outlines; ``labelled``: (text, colour,
        corners) of each label, in order."""
        for item, group in zip(self.curves, groups, strict=True):
            xy = (np.vstack([outline_shape(d, self.cross_px) for d in group]) if group
                  else np.zeros((0, 2)))
            item.setData(x=xy[:, 0], y=xy[:, 1], connect="finite")
        for i, label in enumerate(self.labels):
            if i < len(labelled):
                text, colour, corners = labelled[i]
                top = np.asarray(corners, dtype=float)
                label.setText(text, color=colour)
                label.setPos(top[:, 0].min() + 0.5, top[:, 1].min() + 0.5)
                label.show()
            else:
                label.hide()

    def clear(self) -> None:
        for item in self.curves:
            item.setData(x=np.zeros(0), y=np.zeros(0))
        for label in self.labels:
            label.hide()
        self.shown = type(self.shown)()

    def set_visible(self, on: bool) -> None:
        for item in (*self.curves, *self.labels):
            item.setVisible(on)
        if on:
            for label in self.labels[len(self.shown):]:
                label.hide()


class DetectionOverlay(_Outlines):
    """Outlines, centre crosses, x-axis ticks and score labels (the paper's Fig. 7).

    Parameters
    ----------
    view_box : pg.ViewBox
    max_labels : int, keyword-only
        Labels made at construction; more detections than this get an outline only.
    cross_px : float, keyword-only
        Half-size of the centre cross, image pixels.
    """

    def __init__(self, view_box: pg.ViewBox, *, max_labels: int = 8,
                 cross_px: float = 8.0) -> None:
        super().__init__(view_box, (pg.mkPen(*_GREEN, width=2.5), pg.mkPen(*_RED, width=2)),
                         z=30, max_labels=max_labels, cross_px=cross_px)
        self.accepted_item, self.rejected_item = self.curves
        self.shown: list[Detection] = []

    def _drawable(self, d: Detection, shape) -> bool:
        if d.corners is None or d.centre is None:
            return False
        c = np.asarray(d.corners)
        h, w = shape
        # A wild homography (rejected as implausible) can throw corners far away.
        return bool(np.all(np.isfinite(c)) and np.all(c > (-w, -h)) and np.all(c < (2 * w, 2 * h)))

    def update(self, ident: Identification, *, accepted: bool = True) -> None:
        """Draw the frame's candidates; ``accepted=False`` leaves the accepted ones to a
        :class:`TrackOverlay`, which draws them at camera rate."""
        dets = [d for d in ident.detections if self._drawable(d, ident.frame_shape)
                and (accepted or not d.accepted)]
        dets.sort(key=lambda d: (not d.accepted, -d.inliers))
        self._draw(([d for d in dets if d.accepted], [d for d in dets if not d.accepted]),
                    [(detection_label(d), _GREEN if d.accepted else _RED, d.corners)
                     for d in dets])
        self.shown = dets


def outline_shape(d, cross_px: float) -> np.ndarray:
    """Polyline (NaN-separated) of an outline, centre cross and angle stroke, drawn at
    pixel centres; ``d`` has ``corners``, ``centre`` and ``angle_deg``."""
    c = np.asarray(d.corners, dtype=float) + 0.5
    x, y = np.asarray(d.centre, dtype=float) + 0.5
    s = cross_px
    parts = [c, c[:1], _NAN2,
             [[x - s, y], [x + s, y]], _NAN2, [[x, y - s], [x, y + s]], _NAN2]
    if d.angle_deg is not None:  # the model's x axis at the centre (the gripper's angle)
        a = np.radians(d.angle_deg)
        parts += [[[x, y], [x + 2.5 * s * np.cos(a), y + 2.5 * s * np.sin(a)]], _NAN2]
    return np.vstack(parts)


def track_label(t, now: float) -> str:
    """The overlay text of a track: name, state, age of its last verification."""
    age_ms = max(0.0, (now - t.verified_at) * 1e3)
    head = f"{t.model_name} ✓ verified" if t.verified else f"{t.model_name} ↝ tracked"
    return f"{head} {age_ms:.0f} ms ago\n{t.inliers} flow points · {t.angle_deg:.1f}°"


class TrackOverlay(_Outlines):
    """Tracked objects on every frame: verified solid green, tracked dashed amber.

    Parameters
    ----------
    view_box : pg.ViewBox
    max_labels : int, keyword-only
    cross_px : float, keyword-only
    """

    def __init__(self, view_box: pg.ViewBox, *, max_labels: int = 8,
                 cross_px: float = 8.0) -> None:
        dashed = pg.mkPen(*_AMBER, width=2.5)
        dashed.setStyle(QtCore.Qt.PenStyle.DashLine)
        super().__init__(view_box, (pg.mkPen(*_GREEN, width=2.5), dashed), z=32,
                         max_labels=max_labels, cross_px=cross_px)
        self.verified_item, self.tracked_item = self.curves
        self.shown: tuple = ()
        self.seq: int | None = None

    def update(self, tracked) -> None:
        """Show a ``TrackedFrame`` (its ``tracks``, ``seq``, ``timestamp``)."""
        tracks = tuple(tracked.tracks)
        self._draw(([t for t in tracks if t.verified], [t for t in tracks if not t.verified]),
                   [(track_label(t, tracked.timestamp), _GREEN if t.verified else _AMBER,
                     t.corners) for t in tracks])
        self.shown = tracks
        self.seq = tracked.seq


class HeatMapOverlay:
    """The back projection over the frame: a second, colour-mapped, translucent image.

    Parameters
    ----------
    view_box : pg.ViewBox
    colormap : str, keyword-only
        A pyqtgraph colour map name.
    opacity : float, keyword-only
    """

    def __init__(self, view_box: pg.ViewBox, *, colormap: str = "inferno",
                 opacity: float = 0.55) -> None:
        self.item = pg.ImageItem(axisOrder="row-major")
        self.item.setLookupTable(pg.colormap.get(colormap).getLookupTable(nPts=256, alpha=False))
        self.item.setOpacity(float(opacity))
        self.item.setZValue(10)
        self.item.hide()  # until there is a back projection to show
        view_box.addItem(self.item, ignoreBounds=True)
        self.legend = pg.TextItem(HEAT_MAP_LEGEND, anchor=(0.0, 0.0),
                                  fill=pg.mkBrush(0, 0, 0, 150))
        self.legend.setZValue(32)
        self.legend.setPos(4, 4)
        self.legend.hide()
        view_box.addItem(self.legend, ignoreBounds=True)
        self.model_name = ""   # "" = the strongest back projection of all models
        self.shown_name: str | None = None

    def set_model(self, name: str) -> None:
        self.model_name = name or ""

    def update(self, ident: Identification) -> None:
        bps = ident.back_projections
        if not bps:
            self.clear()
            return
        if self.model_name in bps:
            img, self.shown_name = bps[self.model_name], self.model_name
        else:
            img, self.shown_name = np.maximum.reduce(list(bps.values())), ""
        self.item.setImage(img, autoLevels=False, levels=(0, 255))
        self.item.show()
        self.legend.show()

    def clear(self) -> None:
        self.item.hide()
        self.legend.hide()
        self.shown_name = None

    def set_visible(self, on: bool) -> None:
        self.item.setVisible(on and self.shown_name is not None)
        self.legend.setVisible(on and self.shown_name is not None)


class MatchView(QtWidgets.QWidget):
    """The model crop beside the frame, with lines between matches (the paper's Fig. 6).

    Parameters
    ----------
    gap_px : int, keyword-only
        Space between the crop and the frame, pixels.
    parent : QWidget, optional
    """

    def __init__(self, *, gap_px: int = 24, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.gap_px = int(gap_px)
        self.view = pg.GraphicsView(background=QtGui.QColor(24, 24, 24))
        self.view_box = pg.ViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.view.setCentralItem(self.view_box)
        self.model_item = pg.ImageItem(axisOrder="row-major")
        self.frame_item = pg.ImageItem(axisOrder="row-major")
        self.inlier_lines = pg.PlotCurveItem(pen=pg.mkPen(*_GREEN, width=1.2), connect="pairs")
        self.outlier_lines = pg.PlotCurveItem(pen=pg.mkPen(*_RED, 120, width=1), connect="pairs")
        self.outline = pg.PlotCurveItem(pen=pg.mkPen(*_GREEN, width=2), connect="finite")
        for z, item in enumerate((self.model_item, self.frame_item, self.outlier_lines,
                                  self.inlier_lines, self.outline)):
            item.setZValue(z)
            self.view_box.addItem(item)
        self.caption = QtWidgets.QLabel("no match yet: teach a model")
        self.caption.setObjectName("match_caption")
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.caption)
        lay.addWidget(self.view, 1)
        self.model_name = ""
        self.detection: Detection | None = None
        self._layout_key: tuple | None = None

    def set_model(self, name: str) -> None:
        self.model_name = name or ""

    def update_result(self, result) -> None:
        """Show the best detection of the chosen model (or of any) in a VisionResult."""
        d = best_detection(result.identification, self.model_name)
        model = result.model(d.model_name) if d is not None else None
        if d is None or model is None:
            self.detection = None
            self.caption.setText("no match yet: teach a model" if not result.models
                                 else "no candidate in this frame")
            for item in (self.inlier_lines, self.outlier_lines, self.outline):
                item.setData(x=np.zeros(0), y=np.zeros(0))
            return
        self.detection = d
        crop, frame = model.crop, result.frame.image
        ch, cw = crop.shape[:2]
        fh, fw = frame.shape[:2]
        x0 = cw + self.gap_px   # the frame starts here
        self.model_item.setImage(np.ascontiguousarray(crop[..., ::-1]), autoLevels=False,
                                 levels=(0, 255))
        self.frame_item.setImage(np.ascontiguousarray(frame[..., ::-1]), autoLevels=False,
                                 levels=(0, 255))
        self.frame_item.setPos(x0, 0)
        key = (cw, ch, fw, fh)
        if key != self._layout_key:
            self._layout_key = key
            self.view_box.setRange(QtCore.QRectF(0, 0, x0 + fw, max(ch, fh)), padding=0.02)
        mp = np.asarray(d.model_points, float).reshape(-1, 2) + 0.5
        fp = np.asarray(d.frame_points, float).reshape(-1, 2) + 0.5 + (x0, 0)
        mask = np.asarray(d.inlier_mask, bool).reshape(-1)
        for item, sel in ((self.inlier_lines, mask), (self.outlier_lines, ~mask)):
            seg = np.empty((2 * int(sel.sum()), 2))
            seg[0::2], seg[1::2] = mp[sel], fp[sel]
            item.setData(x=seg[:, 0], y=seg[:, 1], connect="pairs")
        if d.corners is not None and np.all(np.isfinite(d.corners)):
            c = np.asarray(d.corners, float) + 0.5 + (x0, 0)
            c = np.vstack([c, c[:1]])
            self.outline.setPen(pg.mkPen(*(_GREEN if d.accepted else _RED), width=2))
            self.outline.setData(x=c[:, 0], y=c[:, 1])
        else:
            self.outline.setData(x=np.zeros(0), y=np.zeros(0))
        state = "accepted" if d.accepted else f"rejected: {d.reason.value}"
        self.caption.setText(f"{d.model_name}: {d.n_matches} matches, {d.inliers} inliers "
                             f"(green), {d.n_matches - d.inliers} outliers (red) — {state}; "
                             f"{d.detail}")
