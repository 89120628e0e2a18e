"""pyqtgraph plots: gripper force during the grip, detection scores over time.

* :class:`ForcePlot` -- force (N) against time since the grip started, with the
  "held" threshold drawn; cleared at each grip.
* :class:`ScorePlot` -- RANSAC inliers and colour score (0-255) of a model's best
  detection against time, a rolling window.
* :class:`PickPlots` -- both side by side (a bottom tab).

Curves are updated in place with ``setData`` (never recreated).
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pyqtgraph as pg
from PySide6 import QtWidgets

__all__ = ["ForcePlot", "ScorePlot", "PickPlots"]


class ForcePlot(pg.PlotWidget):
    """Gripper force against time during the grip.

    Parameters
    ----------
    min_held_force_n : float, keyword-only
        Drawn as a dashed line: below it a closed gripper holds nothing.
    """

    def __init__(self, *, min_held_force_n: float = 1.0, parent=None) -> None:
        super().__init__(parent=parent, background="w")
        self.setTitle("Gripper force during the grip", color="k")
        self.setLabel("left", "force", units="N")
        self.setLabel("bottom", "time since close", units="s")
        self.showGrid(x=True, y=True, alpha=0.3)
        self.curve = self.plot([], [], pen=pg.mkPen("#1565c0", width=2), symbol="o",
                               symbolSize=4, symbolBrush="#1565c0")
        self.threshold = pg.InfiniteLine(pos=float(min_held_force_n), angle=0,
                                         pen=pg.mkPen("#c62828", style=pg.QtCore.Qt.PenStyle.DashLine))
        self.addItem(self.threshold)
        self._t: list[float] = []
        self._f: list[float] = []

    def start_grip(self) -> None:
        self._t, self._f = [], []
        self.curve.setData([], [])

    def add_sample(self, t_s: float, force_n: float) -> None:
        self._t.append(float(t_s))
        self._f.append(float(force_n))
        self.curve.setData(np.asarray(self._t), np.asarray(self._f))

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """(t, force) arrays shown."""
        return np.asarray(self._t), np.asarray(self._f)


class ScorePlot(pg.GraphicsLayoutWidget):
    """Inliers and colour score of detections over time (rolling ``window`` points)."""

    def __init__(self, *, window: int = 300, parent=None) -> None:
        super().__init__(parent=parent)
        self.setBackground("w")
        self.inlier_plot = self.addPlot(row=0, col=0, title="RANSAC inliers")
        self.colour_plot = self.addPlot(row=0, col=1, title="colour score (0–255)")
        for p in (self.inlier_plot, self.colour_plot):
            p.showGrid(x=True, y=True, alpha=0.3)
            p.setLabel("bottom", "time", units="s")
        self.colour_plot.setXLink(self.inlier_plot)
        self.inlier_plot.setLabel("left", "inliers")
        self.colour_plot.setLabel("left", "mean back projection")
        self.colour_plot.setYRange(0, 255)
        self.inlier_curve = self.inlier_plot.plot([], [], pen=pg.mkPen("#2e7d32", width=2))
        self.colour_curve = self.colour_plot.plot([], [], pen=pg.mkPen("#ef6c00", width=2))
        self._t: deque = deque(maxlen=int(window))
        self._inl: deque = deque(maxlen=int(window))
        self._col: deque = deque(maxlen=int(window))

    def add_scores(self, t_s: float, inliers: float, colour_score: float | None) -> None:
        self._t.append(float(t_s))
        self._inl.append(float(inliers))
        self._col.append(np.nan if colour_score is None else float(colour_score))
        t = np.asarray(self._t)
        self.inlier_curve.setData(t, np.asarray(self._inl))
        self.colour_curve.setData(t, np.asarray(self._col), connect="finite")

    def samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.asarray(self._t), np.asarray(self._inl), np.asarray(self._col)


class PickPlots(QtWidgets.QWidget):
    """The force plot beside the score plot."""

    def __init__(self, *, min_held_force_n: float = 1.0, parent=None) -> None:
        super().__init__(parent)
        self.force = ForcePlot(min_held_force_n=min_held_force_n)
        self.scores = ScorePlot()
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.force, 1)
        lay.addWidget(self.scores, 2)
