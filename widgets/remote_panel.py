"""Remote-control panel: whether a line controller may move the cell (OPC UA), who is
connected, the last remote command and the cell's state."""

from __future__ import annotations

from PySide6 import QtCore, QtWidgets

__all__ = ["RemotePanel"]


class RemotePanel(QtWidgets.QGroupBox):
    """The operator's local/remote switch, as on an arm's teach pendant.

    Parameters
    ----------
    endpoint : str
        Where the server listens (updated by :meth:`set_serving`).

    Signals
    -------
    remote_toggled(bool)
        The operator switched remote control on (True) or off.
    """

    remote_toggled = QtCore.Signal(bool)

    def __init__(self, endpoint: str, *, parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__("Line controller (OPC UA)", parent)
        self.remote_button = QtWidgets.QPushButton()
        self.remote_button.setObjectName("remote_control")
        self.remote_button.setCheckable(True)
        self.remote_button.setToolTip("On: the line controller may run Measure and Pick. "
                                      "The console's Stop always wins and switches this off.")
        self.remote_button.toggled.connect(self._toggled)
        self.endpoint_label = QtWidgets.QLabel(f"starting {endpoint}…")
        self.state_label = QtWidgets.QLabel("state: –")
        self.clients_label = QtWidgets.QLabel("no client connected")
        self.command_label = QtWidgets.QLabel("last remote command: –")
        for label in (self.endpoint_label, self.clients_label, self.command_label):
            label.setWordWrap(True)
            label.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        lay = QtWidgets.QVBoxLayout(self)
        for w in (self.remote_button, self.endpoint_label, self.state_label,
                  self.clients_label, self.command_label):
            lay.addWidget(w)
        self._show_remote(False)

    def _show_remote(self, on: bool) -> None:
        self.remote_button.setText("Remote control: ON" if on else "Remote control: off")
        self.remote_button.setStyleSheet("background: #d08000; font-weight: bold;" if on else "")

    def _toggled(self, on: bool) -> None:
        self._show_remote(on)
        self.remote_toggled.emit(on)

    def set_remote(self, on: bool) -> None:
        """Show the switch's state without emitting :attr:`remote_toggled`."""
        blocked = self.remote_button.blockSignals(True)
        self.remote_button.setChecked(on)
        self.remote_button.blockSignals(blocked)
        self._show_remote(on)

    def set_serving(self, endpoint: str) -> None:
        self.endpoint_label.setText(f"serving {endpoint}")

    def set_failed(self, why: str) -> None:
        self.endpoint_label.setText(f"not serving: {why}")
        self.remote_button.setEnabled(False)

    def set_state(self, state: str, sub: str) -> None:
        self.state_label.setText(f"state: {state}" + (f" ({sub})" if sub else ""))

    def set_clients(self, clients) -> None:
        clients = list(clients)
        self.clients_label.setText("connected: " + ", ".join(clients) if clients
                                   else "no client connected")

    def set_last_command(self, who: str, text: str) -> None:
        self.command_label.setText(f"last remote command: {text} from {who}")
