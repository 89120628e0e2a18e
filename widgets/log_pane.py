"""The log pane: one visible place for every message the console and its links emit."""

from __future__ import annotations

import time

from PySide6 import QtCore, QtGui, QtWidgets

__all__ = ["LogPane"]

_LEVEL_COLOURS = {"debug": "#8a8a8a", "info": "#d0d0d0", "warning": "#e0a030",
                  "error": "#ff5a50"}


class LogPane(QtWidgets.QWidget):
    """Read-only, timestamped, coloured by level; keeps the newest ``max_lines``."""

    def __init__(self, *, max_lines: int = 5000, parent: QtWidgets.QWidget | None = None):
        super().__init__(parent)
        self.text = QtWidgets.QPlainTextEdit(readOnly=True)
        self.text.setMaximumBlockCount(max_lines)
        self.text.setObjectName("log_text")
        font = QtGui.QFontDatabase.systemFont(QtGui.QFontDatabase.SystemFont.FixedFont)
        self.text.setFont(font)
        self.text.setStyleSheet("QPlainTextEdit { background:#141414; }")
        self.level_filter = QtWidgets.QComboBox()
        self.level_filter.addItems(["debug", "info", "warning", "error"])
        self.level_filter.setCurrentText("info")
        self.level_filter.setToolTip("Show messages of this level and above")
        clear = QtWidgets.QToolButton(text="Clear")
        clear.clicked.connect(self.text.clear)
        bar = QtWidgets.QHBoxLayout()
        bar.setContentsMargins(0, 0, 0, 0)
        bar.addWidget(QtWidgets.QLabel("Log"))
        bar.addStretch(1)
        bar.addWidget(self.level_filter)
        bar.addWidget(clear)
        lay = QtWidgets.QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(bar)
        lay.addWidget(self.text)
        self.entries: list[tuple[float, str, str]] = []

    @QtCore.Slot(str, str)
    def append(self, level: str, message: str) -> None:
        level = level.lower() if level.lower() in _LEVEL_COLOURS else "info"
        now = time.time()
        self.entries.append((now, level, message))
        if len(self.entries) > self.text.maximumBlockCount():
            del self.entries[: len(self.entries) - self.text.maximumBlockCount()]
        order = list(_LEVEL_COLOURS)
        if order.index(level) < order.index(self.level_filter.currentText()):
            return
        stamp = time.strftime("%H:%M:%S", time.localtime(now)) + f".{int(now * 1000) % 1000:03d}"
        colour = _LEVEL_COLOURS[level]
        esc = (message.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;"))
        self.text.appendHtml(f'<span style="color:#777">{stamp}</span> '
                             f'<span style="color:{colour}"><b>{level.upper():7}</b> {esc}</span>')

    def messages(self, level: str | None = None) -> list[str]:
        return [m for _, lv, m in self.entries if level is None or lv == level]
