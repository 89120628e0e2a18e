"""The console's OPC UA server (pytest-qt, live simulated cell): remote control off ->
a line controller's Pick is refused with BadInvalidState; switched on -> it runs; the
console's STOP aborts it, takes remote control back and leaves the cell Halted."""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import Future

import pytest
from asyncua import Client, ua
from PySide6 import QtCore

from tests.cell.conftest import CLIENT_KW, cell_node
from tests.pick.conftest import MODEL, fast_settings

LEFT = QtCore.Qt.MouseButton.LeftButton


class LineController:
    """An asyncua client in its own thread (the test's thread runs Qt's loop)."""

    def __init__(self, url: str) -> None:
        self.url = url
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="test-client")
        self._thread.start()
        self.client = Client(url, **CLIENT_KW)
        self.wait(self.client.connect())
        self.idx, self.root = self.wait(cell_node(self.client))

    def submit(self, coro) -> Future:
        return asyncio.run_coroutine_threadsafe(coro, self._loop)

    def wait(self, coro, timeout_s: float = 30.0):
        return self.submit(coro).result(timeout_s)

    def call(self, name: str, *args) -> Future:
        return self.submit(self.root.call_method(f"{self.idx}:{name}", *args))

    def close(self) -> None:
        try:
            self.wait(self.client.disconnect(), 10.0)
        finally:
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(10.0)
            self._loop.close()


@pytest.fixture
def console(qtbot, start_console, pick_data):
    c = start_console(fast_settings(**{"camera.max_fps": 30.0, "opcua.console_server": True,
                                       "opcua.endpoint": "opc.tcp://127.0.0.1:0"}))
    def ready():
        assert c.remote.control.state()[0] == "Operational", c.remote.control.why_not_operational()
        assert MODEL in c.pick.panel.pick_buttons
        srv = c.remote.server
        assert "serving" in c.remote.panel.endpoint_label.text(), (
            srv._ready.is_set(), srv._error, srv._thread and srv._thread.is_alive(), srv.endpoint,
            c.remote.panel.endpoint_label.text())
    qtbot.waitUntil(ready, timeout=90000)  # asyncua loads its address space: seconds
    return c


def test_remote_pick_needs_the_remote_switch_and_the_consoles_stop_wins(qtbot, console,
                                                                        sim_cell):
    panel = console.remote.panel
    line = LineController(console.remote.server.endpoint)
    try:
        qtbot.waitUntil(lambda: "anonymous@127.0.0.1" in panel.clients_label.text(), timeout=5000)
        flange = sim_cell.truth()["flange"]
        refused = line.call("Pick", MODEL, 420.0, 230.0, 0.0)
        qtbot.waitUntil(refused.done, timeout=10000)
        with pytest.raises(ua.uaerrors.BadInvalidState):
            refused.result()
        assert "Pick('yellow_clip'" in panel.command_label.text()
        assert sim_cell.truth()["flange"] == flange and not console.pick.sequence.running

        qtbot.mouseClick(panel.remote_button, LEFT)
        assert console.remote.remote and "ON" in panel.remote_button.text()
        pick = line.call("Pick", MODEL, 420.0, 230.0, 0.0)
        qtbot.waitUntil(lambda: console.pick.sequence.running, timeout=10000)
        qtbot.waitUntil(lambda: console.pick.sequence.step == "move D", timeout=15000)
        qtbot.mouseClick(console.jog.stop_button, LEFT)
        qtbot.waitUntil(pick.done, timeout=10000)
        result, step, *_ = pick.result()
        assert result == "stopped" and step
        assert not console.remote.remote and "off" in panel.remote_button.text()
        assert console.remote.control.state()[0] == "Halted"
        qtbot.waitUntil(lambda: not sim_cell.truth()["moving"], timeout=5000)
        again = line.call("Pick", MODEL, 420.0, 230.0, 0.0)   # remote is off again
        qtbot.waitUntil(again.done, timeout=10000)
        with pytest.raises(ua.uaerrors.BadInvalidState):
            again.result()
    finally:
        line.close()
