"""Stop on a key from anywhere in the application: Esc, even inside an open dialog.

An event filter on the QApplication sees every key press before its receiver does, so
no dialog, spin box or popup can swallow the key (a window-level QShortcut is blocked
by a modal dialog, and an accepted ShortcutOverride keeps it from any shortcut). The
key is not consumed: a dialog still closes on Esc as it always does.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

__all__ = ["STOP_KEY", "STOP_KEY_TEXT", "StopKey"]

STOP_KEY = QtCore.Qt.Key.Key_Escape
STOP_KEY_TEXT = QtGui.QKeySequence(STOP_KEY).toString(
    QtGui.QKeySequence.SequenceFormat.NativeText)  # "Esc"

_KEY_EVENTS = (QtCore.QEvent.Type.ShortcutOverride, QtCore.QEvent.Type.KeyPress)


class StopKey(QtCore.QObject):
    """Emits :attr:`pressed` once per press of the stop key in any window of the app.

    One press reaches the filter several times (the window, then the focus widget and
    its parents; ShortcutOverride, then KeyPress): the first one counts, the rest of
    that dispatch is ignored. Auto-repeat is ignored. :meth:`uninstall` (or deleting
    the object) removes the filter.
    """

    pressed = QtCore.Signal()

    def __init__(self, *, parent: QtCore.QObject | None = None) -> None:
        super().__init__(parent)
        self._app = QtWidgets.QApplication.instance()
        if self._app is None:
            raise RuntimeError("StopKey needs a QApplication")
        self._in_dispatch = False
        self._app.installEventFilter(self)

    def uninstall(self) -> None:
        if self._app is not None:
            self._app.removeEventFilter(self)
            self._app = None

    def eventFilter(self, obj: QtCore.QObject, event: QtCore.QEvent) -> bool:  # noqa: N802
        if (event.type() in _KEY_EVENTS and event.key() == STOP_KEY
                and not event.isAutoRepeat() and not self._in_dispatch):
            self._in_dispatch = True
            QtCore.QTimer.singleShot(0, self._dispatch_done)
            self.pressed.emit()
        return False

    def _dispatch_done(self) -> None:
        self._in_dispatch = False
