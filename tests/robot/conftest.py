"""Robot link fixtures: links that are always closed, and a scripted controller.

Most link tests talk to the real simulated cell (``sim_cell``). The simulator never
sends unsolicited replies, malformed lines or goes silent mid-command, so those cases
use :class:`ScriptedController`: a QTcpServer in the test's own thread that answers
each request line through a function the test gives.
"""

from __future__ import annotations

import dataclasses

import pytest
from PySide6 import QtCore, QtNetwork

from services.robot.link import RobotLink
from services.settings import RobotSettings


class ScriptedController(QtCore.QObject):
    """A loopback TCP peer that answers request lines with ``respond(line) -> [bytes]``."""

    def __init__(self, respond=None, *, on_connect: bytes = b"") -> None:
        super().__init__()
        self.respond = respond or (lambda line: [])
        self.on_connect = on_connect
        self.received: list[bytes] = []
        self.clients: list[QtNetwork.QTcpSocket] = []
        self._buf = b""
        self.server = QtNetwork.QTcpServer(self)
        self.server.newConnection.connect(self._accept)
        assert self.server.listen(QtNetwork.QHostAddress(QtNetwork.QHostAddress.SpecialAddress.LocalHost), 0)
        self.address = ("127.0.0.1", self.server.serverPort())

    def _accept(self) -> None:
        while self.server.hasPendingConnections():
            c = self.server.nextPendingConnection()
            self.clients.append(c)
            c.readyRead.connect(lambda c=c: self._read(c))
            if self.on_connect:
                c.write(self.on_connect)

    def _read(self, c) -> None:
        self._buf += bytes(c.readAll().data())
        while b"\n" in self._buf:
            line, self._buf = self._buf.split(b"\n", 1)
            self.received.append(line)
            for out in self.respond(line):
                c.write(out)

    def send(self, data: bytes) -> None:
        for c in self.clients:
            c.write(data)

    def drop_clients(self) -> None:
        for c in self.clients:
            c.abort()
        self.clients.clear()

    def close(self) -> None:
        self.drop_clients()
        self.server.close()


@pytest.fixture
def make_link():
    """``make_link(**settings_overrides)`` -> RobotLink without pose polling; closed after."""
    links = []

    def _make(*, poll_pose_hz=None, **overrides):
        link = RobotLink(dataclasses.replace(RobotSettings(), **overrides),
                         poll_pose_hz=poll_pose_hz)
        links.append(link)
        return link

    yield _make
    for link in links:
        link.close()


@pytest.fixture
def scripted():
    """``scripted(respond, on_connect=b"")`` -> ScriptedController; closed after."""
    made = []

    def _make(respond=None, **kw):
        c = ScriptedController(respond, **kw)
        made.append(c)
        return c

    yield _make
    for c in made:
        c.close()
