"""Wires the cell's OPC UA server into the console (``settings.opcua.console_server``).

    [line controller] --OPC UA--> [CellServer] --> [CellControl] --> the console's
        PickSequence, vision worker and links (the same ones the pick panel drives)
    [RemotePanel switch] --remote on/off--> CellControl's motion gate
    [JogPanel STOP], [PickPanel Stop] --> remote off + Halted (the console's Stop wins)
    [CellServer.clients_changed], [CellControl.command/state] --> [RemotePanel]

Motion commands from the line controller run only while the operator has switched the
console to remote; Identify (no motion) and Stop are always served.
"""

from __future__ import annotations

from PySide6 import QtCore

__all__ = ["RemoteController", "attach_remote"]


class RemoteController(QtCore.QObject):
    """The console's OPC UA server, its remote switch and its panel."""

    def __init__(self, console, *, parent: QtCore.QObject | None = None) -> None:
        # imported here: a console without the server never loads asyncua
        from services.cell.control import CellControl
        from services.cell.opcua_server import CellServer, ServerConfigError
        from services.paths import data_dir
        from widgets.remote_panel import RemotePanel

        super().__init__(parent if parent is not None else console)
        s = console.settings.opcua
        self.console = console
        self.remote = False
        self._shut = False
        log = console.log_pane.append
        self.panel = RemotePanel(s.endpoint)
        console.window.add_side_panel(self.panel)
        self.control = CellControl(console.pick.sequence, console.vision.worker, console.robot,
                                   console.gripper, camera_ok=lambda: console.latest() is not None,
                                   models=lambda: console.vision.library_widget.models,
                                   motion_allowed=self._motion_allowed, parent=self)
        self.control.log.connect(log)
        self.control.command.connect(self.panel.set_last_command)
        self.control.state_changed.connect(self._on_state)
        self.panel.remote_toggled.connect(self.set_remote)
        console.jog.stop_requested.connect(self.local_stop)
        console.pick.panel.stop_requested.connect(self.local_stop)
        self.server = None
        try:
            self.server = CellServer(self.control, endpoint=s.endpoint, security=s.security,
                                     data_dir=data_dir(), allow_anonymous=s.allow_anonymous,
                                     parent=self)
        except ServerConfigError as exc:
            self.panel.set_failed(str(exc))
            log("error", f"opcua: not serving: {exc}")
            return
        # these signals come from the server's thread: bound methods of objects living in
        # this thread are called queued (a lambda would run in the server thread)
        self.server.log.connect(log)
        self.server.serving.connect(self._on_serving)
        self.server.failed.connect(self._on_failed)
        self.server.clients_changed.connect(self.panel.set_clients)
        self.server.begin()

    @QtCore.Slot(str)
    def _on_serving(self, endpoint: str) -> None:
        self.panel.set_serving(endpoint)
        self.console.log_pane.append("info", f"opcua: serving {endpoint} "
                                     f"({self.console.settings.opcua.security}); remote "
                                     "control off")

    @QtCore.Slot(str)
    def _on_failed(self, why: str) -> None:
        self.panel.set_failed(why)
        self.console.log_pane.append("error", f"opcua: not serving: {why}")

    def _motion_allowed(self) -> str:
        return "" if self.remote else ("remote control is off: the operator has not switched "
                                       "the console to remote")

    @QtCore.Slot(bool)
    def set_remote(self, on: bool) -> None:
        self.remote = bool(on)
        self.panel.set_remote(self.remote)
        self.console.log_pane.append(
            "warning" if on else "info",
            "remote control ON: the line controller may move the cell" if on
            else "remote control off")

    @QtCore.Slot()
    def local_stop(self) -> None:
        """The console's Stop: remote off and Halted (the line controller must wait for
        the operator to switch to remote again, then Reset)."""
        if self.remote:
            self.set_remote(False)
        self.control.halt("Stop on the console", reason="stopped by the operator (console)")

    def _on_state(self, state: str, sub: str) -> None:
        self.panel.set_state(state, sub)
        if sub == "SingleExecution":  # a remote cycle: no jogging meanwhile
            self.console.jog.set_robot_enabled(False)
            self.console.jog.set_gripper_enabled(False)

    def shutdown(self) -> None:
        if self._shut:
            return
        self._shut = True
        self.control.shutdown("the console is closing")
        if self.server is not None:
            self.server.stop()


def attach_remote(console) -> RemoteController | None:
    """The OPC UA server and remote panel, when ``settings.opcua.console_server`` is on."""
    return RemoteController(console) if console.settings.opcua.console_server else None
