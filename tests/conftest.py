"""Suite-wide guards: offscreen Qt, fresh settings and data per test, no leaked threads.

Tests of links and sequences use the real simulator process (``sim_cell``), reached
over real loopback sockets and a real pseudo-terminal.
"""

from __future__ import annotations

import os
import threading
import time

os.environ["QT_QPA_PLATFORM"] = "offscreen"
os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")

import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

# Property tests check what is computed, never how fast: no per-example deadline and no
# too-slow health check (on a loaded 2-core machine both failed tests whose properties
# held). Speed is the benchmarks' business.
settings.register_profile("gripsight", deadline=None,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("gripsight")


@pytest.fixture(autouse=True)
def _fresh_user_dirs(tmp_path_factory, monkeypatch):
    """Every test gets its own config and data directories: no test sees another's
    settings or models, and none touches the real user's."""
    base = tmp_path_factory.mktemp("user")
    monkeypatch.setenv("GRIPSIGHT_CONFIG_DIR", str(base / "config"))
    monkeypatch.setenv("GRIPSIGHT_DATA_DIR", str(base / "data"))
    yield


@pytest.fixture(autouse=True)
def _no_leaked_threads():
    """Fail a test that leaves a Python thread running (workers must be stopped)."""
    before = set(threading.enumerate())
    yield
    deadline = time.monotonic() + 3.0
    while True:
        extra = [t for t in threading.enumerate()
                 if t not in before and t.is_alive() and not t.name.startswith("pydevd")]
        if not extra or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert not extra, f"test left threads running: {[t.name for t in extra]}"


@pytest.fixture
def sim_cell(tmp_path):
    """A real simulated-cell process on loopback ports and a pseudo-terminal."""
    from services.sim.process import SimProcess

    proc = SimProcess.start(seed=7, log_path=tmp_path / "sim.log")
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture(scope="module")
def robotiq_sim(request, tmp_path_factory):
    """A simulated cell with the Robotiq 2F-85 (``--gripper robotiq``), one per test
    module; its scene seed is the module's ``SIM_SEED`` (7 if it has none)."""
    from services.sim.process import SimProcess

    proc = SimProcess.start(seed=getattr(request.module, "SIM_SEED", 7), gripper="robotiq",
                            log_path=tmp_path_factory.mktemp("sim") / "sim.log")
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture
def start_console(qtbot, sim_cell):
    """Build, show and start a Console on ``sim_cell`` with the given settings; every
    console it made is shut down after the test."""
    from app.composition import Console, resolve_endpoints

    made = []

    def _start(settings):
        c = Console(settings, resolve_endpoints(settings, sim_cell), sim=sim_cell)
        made.append(c)
        qtbot.addWidget(c.window)
        c.window.show()
        c.start()
        return c

    yield _start
    for c in made:
        c.shutdown()
