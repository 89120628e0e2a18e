"""Drive widgets as a user would: real mouse events on a viewport."""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets


def _send(widget: QtWidgets.QWidget, kind, pos: QtCore.QPoint, button, buttons) -> None:
    local = QtCore.QPointF(pos)
    glob = QtCore.QPointF(widget.mapToGlobal(pos))
    ev = QtGui.QMouseEvent(kind, local, local, glob, button, buttons,
                           QtCore.Qt.KeyboardModifier.NoModifier)
    QtWidgets.QApplication.sendEvent(widget, ev)


def mouse_drag(qtbot, widget: QtWidgets.QWidget, start: QtCore.QPoint, end: QtCore.QPoint,
               steps: int = 8) -> None:
    """Press the left button at ``start``, move in steps, release at ``end``."""
    left = QtCore.Qt.MouseButton.LeftButton
    none = QtCore.Qt.MouseButton.NoButton
    _send(widget, QtCore.QEvent.Type.MouseButtonPress, start, left, left)
    for i in range(1, steps + 1):
        p = QtCore.QPoint(start.x() + (end.x() - start.x()) * i // steps,
                          start.y() + (end.y() - start.y()) * i // steps)
        _send(widget, QtCore.QEvent.Type.MouseMove, p, none, left)
        qtbot.wait(5)
    _send(widget, QtCore.QEvent.Type.MouseButtonRelease, end, left, none)
