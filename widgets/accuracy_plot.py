"""The accuracy experiment's errors per position, as a picture (``gripsight accuracy
--plot``): |3-D error| and the largest relative error against the target's depth, one
curve per run, the 1 % target drawn. Rendered offscreen and written as a PNG.
"""

from __future__ import annotations

import math

import pyqtgraph as pg
from pyqtgraph.exporters import ImageExporter
from PySide6 import QtCore

__all__ = ["AccuracyPlot"]

_STYLE = {  # run name -> colour, symbol, label
    "paper": ("#1565c0", "o", "paper's method, exact move"),
    "general": ("#2e7d32", "s", "general method, imperfect move"),
    "paper_on_imperfect_move": ("#c62828", "t", "paper's method on the imperfect move "
                                                "(contrast)"),
}


class AccuracyPlot(pg.GraphicsLayoutWidget):
    """Two plots side by side built from ``series``: run name -> the arrays of
    :func:`services.accuracy.position_errors`; ``target_relative`` a fraction."""

    def __init__(self, series: dict, *, target_relative: float, title: str = "",
                 parent=None) -> None:
        super().__init__(parent=parent)
        self.setBackground("w")
        self.resize(1000, 480)
        if title:
            self.addLabel(title, row=0, col=0, colspan=2, color="k", size="11pt")
        self.abs_plot = self.addPlot(row=1, col=0)
        self.rel_plot = self.addPlot(row=1, col=1)
        for plot, label in ((self.abs_plot, "|3-D error| (mm)"),
                            (self.rel_plot, "largest relative error per axis (%)")):
            plot.setLogMode(y=True)
            plot.showGrid(x=True, y=True, alpha=0.3)
            plot.setLabel("left", label, color="k")
            plot.setLabel("bottom", "target depth in the camera frame (mm)", color="k")
            for ax in ("left", "bottom"):
                plot.getAxis(ax).setTextPen("k")
                plot.getAxis(ax).setPen("k")
        self.legend = pg.LegendItem(colCount=1, labelTextColor="k")
        self.addItem(self.legend, row=2, col=0, colspan=2)
        for name, s in series.items():
            colour, symbol, label = _STYLE.get(name, ("#555555", "d", name))
            if not len(s["depth_mm"]):
                continue  # a run that located nothing has no curve
            kw = {"pen": pg.mkPen(colour, width=2), "symbol": symbol, "symbolSize": 8,
                  "symbolBrush": colour, "symbolPen": colour}
            curve = self.abs_plot.plot(s["depth_mm"], s["abs_3d_mm"], **kw)
            self.legend.addItem(curve, f"{label}: mean |3-D error| {s['abs_3d_mm'].mean():.2f} mm, largest "
                                f"relative error {100 * s['max_relative'].max():.2f} %")
            self.rel_plot.plot(s["depth_mm"], 100.0 * s["max_relative"], **kw)
        # on a log axis an InfiniteLine sits at log10 of its value
        target = pg.InfiniteLine(pos=math.log10(100.0 * target_relative), angle=0,
                                 pen=pg.mkPen("k", width=1, style=QtCore.Qt.PenStyle.DashLine),
                                 label=f"target < {100 * target_relative:g} %",
                                 labelOpts={"position": 0.45, "color": "k", "anchors":
                                            [(0, 1), (0, 1)]})
        self.rel_plot.addItem(target)

    def save_png(self, path: str, *, width: int = 1000) -> bool:
        """Render the plots offscreen into ``path`` (PNG) ``width`` px wide."""
        self.show()  # laid out offscreen; never shown on a display
        QtCore.QCoreApplication.processEvents()
        exporter = ImageExporter(self.scene())
        exporter.parameters()["width"] = int(width)
        return bool(exporter.export(str(path)))

