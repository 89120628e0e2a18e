"""Run log view: the last cycles of the run log, newest first (a bottom tab).

It is given the run log object (anything with ``recent(limit) -> list[dict]`` whose
dicts hold the run log's columns) and reads it on :meth:`RunLogView.refresh`.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

__all__ = ["RunLogView", "SHOWN"]

# (column of the run log, header)
SHOWN = (("id", "#"), ("started_at", "started (UTC)"), ("kind", "kind"), ("model", "model"),
         ("result", "result"), ("failed_step", "step"), ("cycle_time_s", "cycle s"),
         ("base_x_mm", "X base"), ("base_y_mm", "Y base"), ("base_z_mm", "Z base"),
         ("disparity_px", "disp. px"), ("grip_force_n", "grip N"), ("held_force_n", "held N"),
         ("error", "error"))
_RESULT_COLOUR = {"success": "#2e7d32", "failed": "#c62828", "stopped": "#ef6c00"}


def _text(key: str, v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.2f}" if key.endswith("_s") or key.endswith("_n") else f"{v:.1f}"
    if key == "started_at":
        return str(v).replace("T", " ")[:23]
    return str(v)


class RunLogView(QtWidgets.QWidget):
    """Table of recent cycles with a Refresh button.

    Parameters
    ----------
    run_log : object with ``recent(limit)``
    limit : int, keyword-only
        Rows shown.
    """

    def __init__(self, run_log, *, limit: int = 200,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.run_log = run_log
        self.limit = int(limit)
        self.table = QtWidgets.QTableWidget(0, len(SHOWN))
        self.table.setObjectName("run_log_table")
        self.table.setHorizontalHeaderLabels([h for _, h in SHOWN])
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.refresh_button = QtWidgets.QPushButton("Refresh")
        self.refresh_button.clicked.connect(self.refresh)
        self.summary = QtWidgets.QLabel("")
        self.summary.setObjectName("run_log_summary")
        self.path_label = QtWidgets.QLabel(str(getattr(run_log, "path", "")))
        self.path_label.setTextInteractionFlags(
            QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        top = QtWidgets.QHBoxLayout()
        top.addWidget(self.summary, 1)
        top.addWidget(self.path_label)
        top.addWidget(self.refresh_button)
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addLayout(top)
        lay.addWidget(self.table)

    def refresh(self) -> None:
        """Read the log again; a problem is shown in the summary line, not raised."""
        try:
            rows = self.run_log.recent(self.limit)
        except Exception as exc:  # a damaged file must not break the console
            self.summary.setText(f"run log unreadable: {exc}")
            return
        self.table.setRowCount(len(rows))
        for r, row in enumerate(rows):
            for c, (key, _h) in enumerate(SHOWN):
                item = QtWidgets.QTableWidgetItem(_text(key, row.get(key)))
                if key == "result":
                    item.setForeground(QtGui.QBrush(QtGui.QColor(
                        _RESULT_COLOUR.get(row.get(key), "#000000"))))
                if key == "error":
                    item.setToolTip(str(row.get(key) or ""))
                self.table.setItem(r, c, item)
        ok = sum(1 for row in rows if row.get("result") == "success")
        self.summary.setText(f"{len(rows)} cycles shown, {ok} successful")

    def rows(self) -> list[list[str]]:
        return [[self.table.item(r, c).text() for c in range(self.table.columnCount())]
                for r in range(self.table.rowCount())]
