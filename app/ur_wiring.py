"""Wiring of the UR controller panel (robot kind "ur" only).

    [URRobotLink] --ur_state, dashboard.state_changed--> [URControllerPanel]
    [URControllerPanel] --action_requested--> [URRobotLink.dashboard_command] --log--> [LogPane]
"""

from __future__ import annotations

from PySide6 import QtCore

__all__ = ["attach_ur", "URWiring"]


class URWiring(QtCore.QObject):
    def __init__(self, console) -> None:
        super().__init__(console)
        from widgets.ur_panel import URControllerPanel

        self.link = console.robot
        self.panel = URControllerPanel()
        console.window.add_side_panel(self.panel)
        self.link.ur_state.connect(self._on_state)
        self.link.dashboard.state_changed.connect(
            lambda st: self.panel.set_dashboard_connected(st == "connected"))
        self.link.state_changed.connect(
            lambda st: self.panel.clear_status() if st != "connected" else None)
        self.panel.action_requested.connect(self._on_action)
        self._rate = QtCore.QTimer(self, interval=1000)
        self._rate.timeout.connect(lambda: self.panel.set_rate(self.link.state_rate_hz))
        self._rate.start()
        self._log = console.log_pane

    def _on_state(self, st) -> None:
        self.panel.set_status(st.robot_mode_name, st.safety_name, st.runtime_name,
                              self.link.remote_control)

    def _on_action(self, action: str) -> None:
        self._log.append("info", f"robot: Dashboard: {action.replace('_', ' ')} requested")
        self.link.dashboard_command(action)

    def shutdown(self) -> None:
        self._rate.stop()


def attach_ur(console) -> URWiring | None:
    """The panel and its wiring when the console drives a UR controller, else None."""
    if console.settings.robot.kind != "ur":
        return None
    return URWiring(console)
