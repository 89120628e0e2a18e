"""Connection indicators for camera, robot and gripper."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from widgets.icons import icon

__all__ = ["ConnectionIndicator", "STATE_COLOURS"]

STATE_COLOURS = {
    "connected": "#2e9e44",
    "connecting": "#d9a400",
    "disconnected": "#7a7a7a",
    "error": "#c62828",
}


class ConnectionIndicator(QtWidgets.QWidget):
    """A state icon and a name; the tooltip holds the detail (address, last error).

    The icons (``assets/icons/status-*.svg``) differ in shape as well as colour: tick,
    open ring, dash, cross.
    """

    def __init__(self, name: str, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.name = name
        self.state = "disconnected"
        self.detail = ""
        self._dot = QtWidgets.QLabel()
        self._dot.setFixedSize(12, 12)
        self._label = QtWidgets.QLabel(name)
        lay = QtWidgets.QHBoxLayout(self)
        lay.setContentsMargins(4, 0, 4, 0)
        lay.addWidget(self._dot)
        lay.addWidget(self._label)
        self.set_state("disconnected")

    @QtCore.Slot(str)
    def set_state(self, state: str, detail: str = "") -> None:
        if state not in STATE_COLOURS:
            raise ValueError(f"unknown connection state {state!r}; "
                             f"expected one of {sorted(STATE_COLOURS)}")
        self.state, self.detail = state, detail
        self._dot.setPixmap(icon(f"status-{state}").pixmap(12, 12))
        self._label.setText(f"{self.name}: {state}")
        self.setToolTip(f"{self.name}: {state}" + (f"\n{detail}" if detail else ""))
