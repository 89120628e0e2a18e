"""The UR controller panel: what the arm's controller reports, and the Dashboard buttons an
operator needs before motion (power on, brake release, unlock a protective stop, close
popups). Shown only for robot kind "ur"; it only emits requests, ``app`` routes them.
"""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

__all__ = ["URControllerPanel", "ACTIONS"]

#: (action, button text, tooltip), in the order an operator needs them.
ACTIONS = (
    ("power_on", "Power on", "Dashboard: power on the arm (the brakes stay on)"),
    ("brake_release", "Release brakes", "Dashboard: release the brakes (powers on first)"),
    ("unlock_protective_stop", "Unlock protective stop",
     "Dashboard: unlock a protective stop (inspect its cause first; e-Series refuses it "
     "for 5 s after the stop)"),
    ("close_safety_popup", "Close safety popup", "Dashboard: close the safety message"),
    ("close_popup", "Close popup", "Dashboard: close the teach pendant's popup"),
    ("power_off", "Power off", "Dashboard: power off the arm"),
)
_ALARM = "color:#b71c1c; font-weight:bold;"


class URControllerPanel(QtWidgets.QGroupBox):
    action_requested = QtCore.Signal(str)  # a key of ACTIONS

    def __init__(self, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("UR controller", parent)
        self.labels = {k: QtWidgets.QLabel("–") for k in ("robot", "safety", "program",
                                                            "control", "rate")}
        for k, lab in self.labels.items():
            lab.setObjectName(f"ur_{k}")
        form = QtWidgets.QFormLayout()
        for key, title in (("robot", "Robot mode"), ("safety", "Safety"), ("program", "Program"),
                           ("control", "Control"), ("rate", "RTDE")):
            form.addRow(title, self.labels[key])
        grid = QtWidgets.QGridLayout()
        self.buttons: dict[str, QtWidgets.QPushButton] = {}
        for i, (action, text, tip) in enumerate(ACTIONS):
            b = QtWidgets.QPushButton(text)
            b.setObjectName(f"ur_{action}")
            b.setToolTip(tip)
            b.clicked.connect(lambda _=False, a=action: self.action_requested.emit(a))
            grid.addWidget(b, i // 2, i % 2)
            self.buttons[action] = b
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(form)
        lay.addLayout(grid)
        self._dashboard = False
        self._robot = self._safety = ""
        self._enable()

    def set_dashboard_connected(self, on: bool) -> None:
        self._dashboard = bool(on)
        if not on:
            self.labels["control"].setText("Dashboard server not connected")
        self._enable()

    def set_status(self, robot_mode: str, safety: str, program: str,
                   remote: bool | None) -> None:
        """Show the controller's state (RTDE's names: RUNNING, PROTECTIVE_STOP, ...)."""
        self._robot, self._safety = robot_mode, safety
        self.labels["robot"].setText(robot_mode)
        self.labels["robot"].setStyleSheet("" if robot_mode == "RUNNING" else _ALARM)
        self.labels["safety"].setText(safety.replace("_", " ").lower())
        self.labels["safety"].setStyleSheet("" if safety in ("NORMAL", "REDUCED") else _ALARM)
        self.labels["program"].setText(program.lower())
        if self._dashboard:
            self.labels["control"].setText({True: "remote", False: "LOCAL: switch the "
                                             "pendant to remote control",
                                             None: "remote (no local mode)"}[remote])
            self.labels["control"].setStyleSheet(_ALARM if remote is False else "")
        self._enable()

    def set_rate(self, hz: float) -> None:
        self.labels["rate"].setText(f"{hz:.0f} Hz")

    def clear_status(self) -> None:
        self._robot = self._safety = ""
        for lab in self.labels.values():
            lab.setText("–")
            lab.setStyleSheet("")
        self._enable()

    def _enable(self) -> None:
        on = self._dashboard
        estop = "EMERGENCY" in self._safety
        powered_off = self._robot == "POWER_OFF"
        self.buttons["power_on"].setEnabled(on and not estop and powered_off)
        self.buttons["brake_release"].setEnabled(
            on and not estop and self._robot in ("POWER_OFF", "POWER_ON", "IDLE"))
        self.buttons["unlock_protective_stop"].setEnabled(on and self._safety == "PROTECTIVE_STOP")
        self.buttons["power_off"].setEnabled(on and self._robot not in ("", "POWER_OFF"))
        for k in ("close_safety_popup", "close_popup"):
            self.buttons[k].setEnabled(on)
