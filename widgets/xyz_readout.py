"""XYZ readout: each measured object's position in the camera and base frames.

One row per object and method: the general triangulation (used for picking) and the
paper's binocular eqs. (2)-(4), with X, Y, Z in camera 1's frame and in the robot base
frame (mm), the disparity (px), the 1-sigma uncertainty of the base position (mm) and
the gap between the two viewing rays (mm). Filled after each two-view measurement.

Below it, each tracked object's image position (centre, angle) on every camera frame,
marked verified or tracked (:meth:`XyzReadout.show_image_positions`); the 3-D
position comes from verified identifications only.

The readout reads a measurement by its attributes (``model``, ``triangulation``,
``binocular``, each with ``camera_mm``, ``base_mm``, ``sigma_base_mm``,
``disparity_px``, ``ray_gap_mm``); it builds nothing.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

__all__ = ["XyzReadout", "COLUMNS"]

COLUMNS = ("object", "method", "camera X, Y, Z mm", "base X, Y, Z mm", "± base mm",
           "disparity px", "ray gap mm")


def _mm(v) -> str:
    return "–" if v is None else f"{v:.1f}"


class XyzReadout(QtWidgets.QGroupBox):
    """Per-object X, Y, Z (mm), camera and base frames, disparity and uncertainty."""

    def __init__(self, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("3-D position (two views)", parent)
        self.table = QtWidgets.QTableWidget(0, len(COLUMNS))
        self.table.setObjectName("xyz_table")
        self.table.setHorizontalHeaderLabels(COLUMNS)
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QtWidgets.QAbstractItemView.EditTrigger.NoEditTriggers)
        self.table.horizontalHeader().setSectionResizeMode(
            QtWidgets.QHeaderView.ResizeMode.ResizeToContents)
        self.table.setMinimumHeight(90)
        self.note = QtWidgets.QLabel("no measurement yet: Measure or Pick an object")
        self.note.setObjectName("xyz_note")
        self.note.setWordWrap(True)
        self.image_positions = QtWidgets.QLabel("image: no object tracked")
        self.image_positions.setObjectName("xyz_image_positions")
        self.image_positions.setToolTip("Centre and angle of each object in the live image, "
                                        "every frame: verified (the newest identification "
                                        "agrees) or tracked (optical flow alone)")
        lay = QtWidgets.QVBoxLayout(self)
        lay.addWidget(self.table)
        lay.addWidget(self.image_positions)
        lay.addWidget(self.note)
        self._rows: dict[tuple[str, str], int] = {}

    def rows(self) -> list[list[str]]:
        """The table's text, row by row (what the operator reads)."""
        return [[self.table.item(r, c).text() if self.table.item(r, c) else ""
                 for c in range(self.table.columnCount())] for r in range(self.table.rowCount())]

    def _row_for(self, name: str, method: str) -> int:
        key = (name, method)
        if key not in self._rows:
            r = self.table.rowCount()
            self.table.insertRow(r)
            self._rows[key] = r
        return self._rows[key]

    def _fill(self, name: str, label: str, p) -> None:
        r = self._row_for(name, label)
        cam = p.camera_mm
        base = p.base_mm or (None, None, None)
        sig = p.sigma_base_mm
        cells = [name, label, ", ".join(_mm(v) for v in cam), ", ".join(_mm(v) for v in base),
                 "–" if sig is None else ", ".join(f"{v:.1f}" for v in sig),
                 f"{p.disparity_px:.1f}", f"{p.ray_gap_mm:.2f}"]
        for c, text in enumerate(cells):
            item = QtWidgets.QTableWidgetItem(text)
            if c >= 2:
                item.setTextAlignment(QtCore.Qt.AlignmentFlag.AlignRight
                                      | QtCore.Qt.AlignmentFlag.AlignVCenter)
            self.table.setItem(r, c, item)

    def show_image_positions(self, tracked) -> None:
        """Each track's centre (px) and angle on a frame (a ``TrackedFrame``)."""
        lines = [f"image: {t.model_name} ({t.centre[0]:.1f}, {t.centre[1]:.1f}) px · "
                 f"{t.angle_deg:.1f}° · {t.state}" for t in tracked.tracks]
        text = "\n".join(lines) if lines else "image: no object tracked"
        if text != self.image_positions.text():
            self.image_positions.setText(text)

    def show_measurement(self, m) -> None:
        """Show (or update) one object's measurement."""
        name = str(m.model)
        self._fill(name, "triangulation", m.triangulation)
        if m.binocular is not None:
            self._fill(name, "paper (2)-(4)", m.binocular)
        v1, v2 = m.view1, m.view2
        note = (f"{name}: views at flange ({v1.pose.x:.1f}, {v1.pose.y:.1f}, {v1.pose.z:.1f}) "
                f"and ({v2.pose.x:.1f}, {v2.pose.y:.1f}, {v2.pose.z:.1f}) mm; baseline "
                f"{m.triangulation.baseline_mm:.1f} mm")
        if m.binocular is None and getattr(m, "binocular_error", ""):
            note += f"; paper's method: {m.binocular_error}"
        self.note.setText(note)
