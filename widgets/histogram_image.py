"""numpy images as Qt pixmaps, and the hue–saturation histogram view of the teach preview.

The histogram picture itself is drawn by :func:`services.vision.histogram.histogram_image`
(16 x 16 cells, hue down 0–180, saturation across 0–255, each cell in its bin's hue and
saturation, brightness by its probability); this module only frames it with axis labels.
"""

from __future__ import annotations

import numpy as np
from PySide6 import QtCore, QtGui, QtWidgets

__all__ = ["bgr_to_qimage", "bgr_to_pixmap", "HistogramView"]


def bgr_to_qimage(image: np.ndarray) -> QtGui.QImage:
    """A deep-copied QImage of an (H, W, 3) uint8 BGR or (H, W) uint8 grey image.

    Raises
    ------
    ValueError
        For any other shape or dtype.
    """
    a = np.asarray(image)
    if a.dtype != np.uint8 or a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3) \
            or 0 in a.shape:
        raise ValueError(f"expected an (H, W, 3) BGR or (H, W) grey uint8 image, got "
                         f"shape {a.shape} dtype {a.dtype}")
    if a.ndim == 2:
        a = np.ascontiguousarray(a)
        fmt = QtGui.QImage.Format.Format_Grayscale8
    else:
        a = np.ascontiguousarray(a[..., ::-1])
        fmt = QtGui.QImage.Format.Format_RGB888
    h, w = a.shape[:2]
    return QtGui.QImage(a.data, w, h, int(a.strides[0]), fmt).copy()


def bgr_to_pixmap(image: np.ndarray, *, max_side: int | None = None) -> QtGui.QPixmap:
    """A QPixmap of a BGR image, scaled down (smoothly) to fit ``max_side`` if given."""
    pix = QtGui.QPixmap.fromImage(bgr_to_qimage(image))
    if max_side is not None and max(pix.width(), pix.height()) > max_side:
        pix = pix.scaled(max_side, max_side, QtCore.Qt.AspectRatioMode.KeepAspectRatio,
                         QtCore.Qt.TransformationMode.SmoothTransformation)
    return pix


class HistogramView(QtWidgets.QWidget):
    """The H–S histogram picture with its axes: hue 0–180 down, saturation 0–255 across.

    Parameters
    ----------
    parent : QWidget, optional
    """

    def __init__(self, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.picture = QtWidgets.QLabel()
        self.picture.setObjectName("histogram_picture")
        self.picture.setFixedSize(192, 192)
        self.picture.setStyleSheet("background:#000;")
        self.picture.setToolTip("Hue–saturation histogram of the crop (16 x 16 bins): "
                                "row = hue, column = saturation, brightness = probability")
        self.image: np.ndarray | None = None
        hue = QtWidgets.QLabel("hue\n0\n↓\n180")
        hue.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        sat = QtWidgets.QLabel("saturation 0 → 255")
        sat.setAlignment(QtCore.Qt.AlignmentFlag.AlignCenter)
        grid = QtWidgets.QGridLayout(self)
        grid.setContentsMargins(0, 0, 0, 0)
        grid.addWidget(sat, 0, 1)
        grid.addWidget(hue, 1, 0)
        grid.addWidget(self.picture, 1, 1)

    def set_image(self, image_bgr: np.ndarray | None) -> None:
        """Show a histogram picture (from ``histogram_image``), or nothing."""
        self.image = None if image_bgr is None else np.asarray(image_bgr)
        if image_bgr is None:
            self.picture.clear()
            return
        self.picture.setPixmap(bgr_to_pixmap(image_bgr).scaled(
            self.picture.size(), QtCore.Qt.AspectRatioMode.IgnoreAspectRatio,
            QtCore.Qt.TransformationMode.FastTransformation))
