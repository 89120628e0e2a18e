"""One simulator process per test module (start-up costs ~0.6 s), reset before each test."""

from __future__ import annotations

import pytest

from services.sim.process import SimProcess


@pytest.fixture(scope="module")
def sim_module(tmp_path_factory):
    proc = SimProcess.start(seed=7, log_path=tmp_path_factory.mktemp("sim") / "sim.log")
    try:
        yield proc
    finally:
        proc.stop()


@pytest.fixture
def sim(sim_module):
    """The module's cell, reset: robot server up, robot home, seed-7 scene, objects mode."""
    sim_module.control("robot_server", up=True)
    sim_module.control("robot_mute", mute=False)
    sim_module.control("gripper_mute", mute=False)
    sim_module.control("home")
    sim_module.control("gripper_fault", fault=0)
    sim_module.control("scene", seed=7)
    sim_module.control("mode", mode="objects")
    return sim_module
