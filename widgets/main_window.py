"""The main window, laid out like the paper's HMI (Fig. 7).

Live camera pane on the left; the object panels (library, XYZ readout, pick buttons)
and the jog panel on the right; the log at the bottom; connection indicators and the
camera rate in the status bar. It builds only views; ``app`` connects them to links.
"""

from __future__ import annotations

from PySide6 import QtCore, QtGui, QtWidgets

from widgets.camera_pane import CameraPane
from widgets.icons import app_icon
from widgets.jog_panel import JogPanel
from widgets.log_pane import LogPane
from widgets.status import ConnectionIndicator

__all__ = ["MainWindow"]


class MainWindow(QtWidgets.QMainWindow):
    settings_requested = QtCore.Signal()
    about_requested = QtCore.Signal()
    closing = QtCore.Signal()

    def __init__(self, *, jog_step_mm: float = 10.0, force_n: float = 8.0,
                 max_force_n: float = 40.0,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("Gripsight — eye-in-hand picking console")
        self.resize(1400, 880)
        self.setWindowIcon(app_icon())
        self.camera_pane = CameraPane()
        self.jog_panel = JogPanel(step_mm=jog_step_mm, force_n=force_n, max_force_n=max_force_n)
        self.log_pane = LogPane()
        self.indicators = {name: ConnectionIndicator(name) for name in ("camera", "robot", "gripper")}

        self.side = QtWidgets.QWidget()
        self.side.setMinimumWidth(380)
        self.side_layout = QtWidgets.QVBoxLayout(self.side)
        self.side_layout.setContentsMargins(4, 0, 0, 0)
        self.side_layout.addStretch(1)
        self.side_layout.addWidget(self.jog_panel)
        side_scroll = QtWidgets.QScrollArea()
        side_scroll.setWidgetResizable(True)
        side_scroll.setWidget(self.side)
        side_scroll.setFrameShape(QtWidgets.QFrame.Shape.NoFrame)

        top = QtWidgets.QSplitter(QtCore.Qt.Orientation.Horizontal)
        top.addWidget(self.camera_pane)
        top.addWidget(side_scroll)
        top.setStretchFactor(0, 3)
        top.setStretchFactor(1, 1)
        top.setSizes([1000, 400])  # the side panels at their width, not squeezed to a sliver
        self.bottom_tabs = QtWidgets.QTabWidget()
        self.bottom_tabs.addTab(self.log_pane, "Log")
        main = QtWidgets.QSplitter(QtCore.Qt.Orientation.Vertical)
        main.addWidget(top)
        main.addWidget(self.bottom_tabs)
        main.setStretchFactor(0, 4)
        main.setStretchFactor(1, 1)
        self.setCentralWidget(main)
        self.splitters = {"top": top, "main": main}  # remembered between runs

        bar = self.statusBar()
        for ind in self.indicators.values():
            bar.addPermanentWidget(ind)
        menu = self.menuBar().addMenu("&Console")
        act = QtGui.QAction("&Settings…", self)
        act.triggered.connect(self.settings_requested)
        menu.addAction(act)
        quit_act = QtGui.QAction("&Quit", self)
        quit_act.setShortcut(QtGui.QKeySequence.StandardKey.Quit)
        quit_act.triggered.connect(self.close)
        menu.addAction(quit_act)
        self.view_menu = self.menuBar().addMenu("&View")
        self.menuBar().addMenu("&Tools")  # filled by the wiring (calibration); Help stays last
        self.help_menu = self.menuBar().addMenu("&Help")
        self.about_action = QtGui.QAction("&About Gripsight…", self)
        self.about_action.triggered.connect(self.about_requested)
        self.help_menu.addAction(self.about_action)
        self.logo = QtWidgets.QLabel()  # kept: PySide does not hand a corner widget over
        self.logo.setObjectName("logo")
        self.logo.setPixmap(self.windowIcon().pixmap(22, 22))
        self.logo.setToolTip("Gripsight")
        self.logo.setContentsMargins(0, 0, 6, 0)
        self.menuBar().setCornerWidget(self.logo, QtCore.Qt.Corner.TopRightCorner)

    def add_side_panel(self, widget: QtWidgets.QWidget, *, stretch: int = 0) -> None:
        """Add an object panel (library, readout, pick buttons) above the jog panel."""
        self.side_layout.insertWidget(self.side_layout.count() - 2, widget, stretch)

    def add_bottom_tab(self, widget: QtWidgets.QWidget, title: str) -> None:
        self.bottom_tabs.addTab(widget, title)

    def save_layout(self, store: QtCore.QSettings) -> None:
        """Keep the window's geometry and splitter sizes in ``store``."""
        store.setValue("window/geometry", self.saveGeometry())
        for name, sp in self.splitters.items():
            store.setValue(f"window/splitter_{name}", sp.saveState())
        store.sync()

    def restore_layout(self, store: QtCore.QSettings) -> None:
        """Put back what :meth:`save_layout` kept (nothing kept: the defaults stay)."""
        geometry = store.value("window/geometry")
        if isinstance(geometry, QtCore.QByteArray) and not geometry.isEmpty():
            self.restoreGeometry(geometry)
        for name, sp in self.splitters.items():
            state = store.value(f"window/splitter_{name}")
            if isinstance(state, QtCore.QByteArray) and not state.isEmpty():
                sp.restoreState(state)

    def closeEvent(self, event: QtGui.QCloseEvent) -> None:  # noqa: N802 (Qt name)
        self.closing.emit()
        super().closeEvent(event)
