"""Help → About: the icon, what Gripsight is, the versions it runs on, its devices."""

from __future__ import annotations

import html

from PySide6 import QtCore, QtWidgets

from widgets.icons import app_icon

__all__ = ["AboutDialog"]


class AboutDialog(QtWidgets.QDialog):
    """Shows ``versions`` (name -> version) and ``devices`` (one line each); the text
    can be selected and copied into a support request."""

    def __init__(self, versions: dict[str, str], devices: list[str], *,
                 parent: QtWidgets.QWidget | None = None) -> None:
        super().__init__(parent)
        self.setWindowTitle("About Gripsight")
        self.setObjectName("about_dialog")
        logo = QtWidgets.QLabel()
        logo.setPixmap(app_icon().pixmap(96, 96))
        logo.setAlignment(QtCore.Qt.AlignmentFlag.AlignTop)
        rows = "".join(f"<tr><td>{html.escape(k)}</td><td><b>{html.escape(v)}</b></td></tr>"
                       for k, v in versions.items())
        devs = "".join(f"<li>{html.escape(d)}</li>" for d in devices)
        self.text = QtWidgets.QLabel(
            f"<h2>Gripsight {html.escape(versions.get('Gripsight', ''))}</h2>"
            "<p>Operator console for vision-guided picking with an eye-in-hand camera: "
            "SURF and hue–saturation back projection, two-view 3-D position, robot and "
            "gripper links, and a simulated cell.</p>"
            f"<table cellspacing='0' cellpadding='2'>{rows}</table>"
            f"<p>Configured devices:</p><ul>{devs}</ul>")
        self.text.setObjectName("about_text")
        self.text.setTextFormat(QtCore.Qt.TextFormat.RichText)
        self.text.setWordWrap(True)
        self.text.setTextInteractionFlags(QtCore.Qt.TextInteractionFlag.TextSelectableByMouse)
        buttons = QtWidgets.QDialogButtonBox(QtWidgets.QDialogButtonBox.StandardButton.Close)
        buttons.rejected.connect(self.reject)
        top = QtWidgets.QHBoxLayout()
        top.addWidget(logo)
        top.addWidget(self.text, 1)
        lay = QtWidgets.QVBoxLayout(self)
        lay.addLayout(top)
        lay.addWidget(buttons)
        self.resize(520, 380)
        self.versions, self.devices = dict(versions), list(devices)
