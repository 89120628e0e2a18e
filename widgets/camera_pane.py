"""The live camera pane: one row-major pyqtgraph ImageItem updated in place.

The operator teaches an object by dragging a box on the image (teach mode). Overlays
(keypoints, outlines, heat map) are items added to :attr:`CameraPane.view_box` and
updated, not recreated.
"""

from __future__ import annotations

import time

import numpy as np
import pyqtgraph as pg
from PySide6 import QtCore, QtGui, QtWidgets

__all__ = ["CameraPane", "TeachViewBox"]


class TeachViewBox(pg.ViewBox):
    """A ViewBox whose left-drag draws a rubber band in teach mode, in image pixels."""

    roi_dragged = QtCore.Signal(object)   # (x, y, w, h) ints, while dragging
    roi_selected = QtCore.Signal(object)  # (x, y, w, h) ints, on release

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.teach_mode = False
        self.image_shape: tuple[int, int] | None = None  # (H, W)
        self._band = QtWidgets.QGraphicsRectItem()
        pen = QtGui.QPen(QtGui.QColor(255, 220, 0), 0)
        pen.setCosmetic(True)
        pen.setWidth(2)
        pen.setStyle(QtCore.Qt.PenStyle.DashLine)
        self._band.setPen(pen)
        self._band.setBrush(QtGui.QBrush(QtGui.QColor(255, 220, 0, 40)))
        self._band.setZValue(1000)
        self._band.hide()
        self.addItem(self._band, ignoreBounds=True)

    def _clip_rect(self, p0: QtCore.QPointF, p1: QtCore.QPointF) -> tuple[int, int, int, int]:
        x0, x1 = sorted((p0.x(), p1.x()))
        y0, y1 = sorted((p0.y(), p1.y()))
        if self.image_shape is not None:
            h, w = self.image_shape
            x0, x1 = max(0.0, x0), min(float(w), x1)
            y0, y1 = max(0.0, y0), min(float(h), y1)
        x, y = int(round(x0)), int(round(y0))
        return x, y, max(0, int(round(x1)) - x), max(0, int(round(y1)) - y)

    def mouseDragEvent(self, ev, axis=None) -> None:  # noqa: N802 (Qt name)
        if not self.teach_mode or ev.button() != QtCore.Qt.MouseButton.LeftButton:
            super().mouseDragEvent(ev, axis)
            return
        ev.accept()
        p0 = self.mapSceneToView(ev.buttonDownScenePos())
        p1 = self.mapSceneToView(ev.scenePos())
        rect = self._clip_rect(p0, p1)
        self._band.setRect(QtCore.QRectF(*rect))
        self._band.show()
        if ev.isFinish():
            self.roi_selected.emit(rect)
        else:
            self.roi_dragged.emit(rect)

    def show_band(self, rect: tuple[int, int, int, int] | None) -> None:
        if rect is None:
            self._band.hide()
        else:
            self._band.setRect(QtCore.QRectF(*rect))
            self._band.show()


class CameraPane(QtWidgets.QWidget):
    """Shows the newest camera frame; emits ``roi_selected`` after a teach drag.

    Parameters
    ----------
    parent : QWidget, optional
    """

    roi_selected = QtCore.Signal(object)  # (x, y, w, h) in image pixels
    teach_mode_changed = QtCore.Signal(bool)

    def __init__(self, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.view = pg.GraphicsView(background=QtGui.QColor(24, 24, 24))
        self.view_box = TeachViewBox(lockAspect=True, invertY=True, enableMenu=False)
        self.view.setCentralItem(self.view_box)
        self.image_item = pg.ImageItem(axisOrder="row-major")
        self.view_box.addItem(self.image_item)
        self._placeholder = pg.TextItem("waiting for the camera…", color=(200, 200, 200),
                                        anchor=(0.5, 0.5))
        self.view_box.addItem(self._placeholder, ignoreBounds=True)
        self._placeholder.setPos(320, 240)
        self.view_box.setRange(QtCore.QRectF(0, 0, 640, 480), padding=0)

        self.teach_button = QtWidgets.QToolButton(text="Teach: drag a box")
        self.teach_button.setCheckable(True)
        self.teach_button.setToolTip("Teach mode: drag a rectangle around the object on the image")
        self.teach_button.toggled.connect(self.set_teach_mode)
        self.fps_label = QtWidgets.QLabel("– fps")
        self.fps_label.setObjectName("camera_fps")
        self.source_label = QtWidgets.QLabel("")
        self.source_label.setObjectName("camera_source")
        bar = QtWidgets.QHBoxLayout()
        bar.setContentsMargins(0, 0, 0, 0)
        bar.addWidget(self.teach_button)
        bar.addStretch(1)
        bar.addWidget(self.source_label)
        bar.addWidget(self.fps_label)
        self.overlay_bar = QtWidgets.QHBoxLayout()  # overlay toggles are added here
        self.overlay_bar.setContentsMargins(0, 0, 0, 0)
        bar.insertLayout(1, self.overlay_bar)

        layout = QtWidgets.QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addLayout(bar)
        layout.addWidget(self.view, 1)

        self.view_box.roi_selected.connect(self._on_roi)
        self.frames_shown = 0
        self._shape: tuple[int, int] | None = None
        self._fps_t0: float | None = None  # the rate window starts at a frame
        self._fps_n = 0
        self.fps = 0.0
        self.last_frame: np.ndarray | None = None

    # --- frames -------------------------------------------------------------------------
    def set_frame(self, image_bgr: np.ndarray) -> None:
        """Show a (H, W, 3) uint8 BGR frame (or (H, W) grey), in place."""
        if image_bgr.ndim == 3:
            rgb = image_bgr[..., ::-1]
        else:
            rgb = image_bgr
        self.image_item.setImage(rgb, autoLevels=False, levels=(0, 255))
        self.last_frame = image_bgr
        shape = image_bgr.shape[:2]
        if shape != self._shape:
            self._shape = shape
            self.view_box.image_shape = shape
            self.view_box.setRange(QtCore.QRectF(0, 0, shape[1], shape[0]), padding=0)
            self._placeholder.hide()
        self.frames_shown += 1
        now = time.monotonic()
        if self._fps_t0 is None:
            self._fps_t0, self._fps_n = now, 0
            return
        self._fps_n += 1  # frame intervals since the window's first frame
        if now - self._fps_t0 >= 1.0:
            self.fps = self._fps_n / (now - self._fps_t0)
            self.fps_label.setText(f"{self.fps:4.1f} fps")
            self._fps_t0, self._fps_n = now, 0

    def show_message(self, text: str) -> None:
        """A line over the image, e.g. when the camera is lost."""
        self._fps_t0 = None  # the rate restarts with the next frame
        self._placeholder.setText(text)
        if self._shape:
            self._placeholder.setPos(self._shape[1] / 2, self._shape[0] / 2)
        self._placeholder.show()

    def clear_message(self) -> None:
        if self._shape:
            self._placeholder.hide()

    def set_source(self, text: str) -> None:
        self.source_label.setText(text)

    # --- teaching -----------------------------------------------------------------------
    @QtCore.Slot(bool)
    def set_teach_mode(self, on: bool) -> None:
        self.view_box.teach_mode = bool(on)
        self.view.setCursor(QtCore.Qt.CursorShape.CrossCursor if on
                            else QtCore.Qt.CursorShape.ArrowCursor)
        if self.teach_button.isChecked() != on:
            self.teach_button.setChecked(on)
        if not on:
            self.view_box.show_band(None)
        self.teach_mode_changed.emit(bool(on))

    def _on_roi(self, rect) -> None:
        if rect[2] > 0 and rect[3] > 0:
            self.roi_selected.emit(rect)

    def image_to_widget(self, x: float, y: float) -> QtCore.QPoint:
        """Viewport coordinates of image pixel (x, y) (used by tests and tools)."""
        scene = self.view_box.mapViewToScene(QtCore.QPointF(x, y))
        return self.view.mapFromScene(scene)
