"""Jog panel: step the robot along base x/y/z, go home, open/close the gripper, stop.

The panel only emits requests; ``app`` routes them to the real links.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

from services.geometry import Pose
from widgets.icons import icon

__all__ = ["JogPanel"]


class JogPanel(QtWidgets.QGroupBox):
    jog_requested = QtCore.Signal(str, float)   # axis "x"|"y"|"z", signed step mm
    home_requested = QtCore.Signal()
    open_requested = QtCore.Signal()
    close_requested = QtCore.Signal(float)      # force N
    stop_requested = QtCore.Signal()

    def __init__(self, *, step_mm: float = 10.0, force_n: float = 8.0,
                 max_force_n: float = 40.0, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Jog", parent)
        self.step = QtWidgets.QDoubleSpinBox(decimals=1, minimum=0.1, maximum=200.0,
                                             suffix=" mm", value=step_mm)
        self.step.setToolTip("Distance of one jog step, base frame")
        self.force = QtWidgets.QDoubleSpinBox(decimals=1, minimum=0.5, maximum=max_force_n,
                                              suffix=" N", value=force_n)
        self.force.setToolTip("Grip force of Close")
        grid = QtWidgets.QGridLayout()
        self.buttons: dict[str, QtWidgets.QPushButton] = {}
        for col, axis in enumerate("xyz"):
            for row, sign in enumerate((+1, -1)):
                name = f"{'+' if sign > 0 else '−'}{axis.upper()}"
                b = QtWidgets.QPushButton(name)
                b.setObjectName(f"jog_{'plus' if sign > 0 else 'minus'}_{axis}")
                b.setAutoRepeat(False)
                b.clicked.connect(lambda _=False, a=axis, s=sign:
                                  self.jog_requested.emit(a, s * self.step.value()))
                grid.addWidget(b, row, col)
                self.buttons[b.objectName()] = b
        self.home_button = QtWidgets.QPushButton("Home")
        self.home_button.clicked.connect(self.home_requested)
        self.open_button = QtWidgets.QPushButton("Open")
        self.open_button.clicked.connect(self.open_requested)
        self.close_button = QtWidgets.QPushButton("Close")
        self.close_button.clicked.connect(lambda: self.close_requested.emit(self.force.value()))
        self.stop_button = QtWidgets.QPushButton("STOP")
        self.stop_button.setObjectName("emergency_stop")
        self.stop_button.setToolTip("Stop the robot and the gripper at once")
        self.stop_button.setStyleSheet(
            "QPushButton { background:#b71c1c; color:white; font-weight:bold; padding:6px; }")
        self.stop_button.setIcon(icon("stop"))
        self.stop_button.clicked.connect(self.stop_requested)
        self.pose_label = QtWidgets.QLabel("pose: –")
        self.pose_label.setObjectName("pose_label")
        self.pose_label.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        self.gripper_label = QtWidgets.QLabel("gripper: –")
        self.gripper_label.setObjectName("gripper_label")

        form = QtWidgets.QFormLayout()
        form.addRow("Step", self.step)
        form.addRow("Force", self.force)
        row = QtWidgets.QHBoxLayout()
        row.addWidget(self.home_button)
        row.addWidget(self.open_button)
        row.addWidget(self.close_button)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(grid)
        lay.addLayout(form)
        lay.addLayout(row)
        lay.addWidget(self.pose_label)
        lay.addWidget(self.gripper_label)
        lay.addWidget(self.stop_button)
        self.set_robot_enabled(False)
        self.set_gripper_enabled(False)

    def show_stop_key(self, key: str) -> None:
        """Name the key that stops from anywhere (``app`` wires it) on the button."""
        self.stop_button.setText(f"STOP  ({key})")
        self.stop_button.setToolTip(f"Stop the robot and the gripper at once ({key}, from "
                                    "any window of the console)")

    def set_robot_enabled(self, on: bool) -> None:
        for b in self.buttons.values():
            b.setEnabled(on)
        self.home_button.setEnabled(on)

    def set_gripper_enabled(self, on: bool) -> None:
        self.open_button.setEnabled(on)
        self.close_button.setEnabled(on)

    @QtCore.Slot(object)
    def set_pose(self, pose: Pose) -> None:
        self.pose_label.setText(
            f"pose: x {pose.x:7.1f}  y {pose.y:7.1f}  z {pose.z:7.1f} mm   "
            f"rx {pose.rx:6.1f}  ry {pose.ry:6.1f}  rz {pose.rz:6.1f}°")

    @QtCore.Slot(object)
    def set_gripper_status(self, st) -> None:
        held = "holding" if st.held else "empty"
        fault = f"  fault {st.fault}" if st.fault else ""
        self.gripper_label.setText(
            f"gripper: {st.state.lower()}  {st.opening_mm:5.1f} mm  {st.force_n:5.1f} N  "
            f"{held}{fault}")
