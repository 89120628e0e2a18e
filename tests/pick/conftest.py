"""Fixtures of the pick tests: a calibration and a taught yellow clip made once per
session (the real headless calibration and the real teaching from the simulated
camera), copied into each test's fresh data directory; fast motion settings; a
headless cell (links, capture, vision, sequence) on the ``sim_cell`` process."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from services.settings import Settings, with_value

MODEL = "yellow_clip"


def fast_settings(**overrides) -> Settings:
    """Defaults with faster motions (the simulated robot is real-time), for the tests."""
    s = Settings()
    for key, value in {"robot.max_speed_mm_s": 1000.0, "robot.speed_mm_s": 600.0,
                       "pick.step_timeout_s": 15.0, **overrides}.items():
        s = with_value(s, key, value)
    return s


@pytest.fixture(scope="session")
def pick_assets(tmp_path_factory, qapp):
    """A folder with camera.yaml, hand_eye.yaml and models/yellow_clip, made once."""
    from app.headless_pick import HeadlessCell, teach_from_sim
    from services.pick.calibration_choice import ensure_calibration
    from services.sim.process import SimProcess
    from services.vision.models import ModelLibrary

    root = tmp_path_factory.mktemp("pick_assets")
    old = os.environ.get("GRIPSIGHT_DATA_DIR")
    os.environ["GRIPSIGHT_DATA_DIR"] = str(root)
    try:
        settings = fast_settings()
        cal = ensure_calibration(settings, simulated=True, seed=1)
        sim = SimProcess.start(seed=3, log_path=root / "sim.log")
        cell = None
        try:
            cell = HeadlessCell(settings, sim, cal, [])
            cell.wait_ready()
            model, _msg = teach_from_sim(cell, cal, MODEL)
        finally:
            if cell is not None:
                cell.close()
            sim.stop()
        ModelLibrary(root / "models").add(model)
    finally:
        if old is None:
            os.environ.pop("GRIPSIGHT_DATA_DIR", None)
        else:
            os.environ["GRIPSIGHT_DATA_DIR"] = old
    return root


@pytest.fixture
def pick_data(pick_assets):
    """This test's data directory holding the session's calibration and model."""
    data = Path(os.environ["GRIPSIGHT_DATA_DIR"])
    data.mkdir(parents=True, exist_ok=True)
    for name in ("camera.yaml", "hand_eye.yaml"):
        shutil.copy(pick_assets / name, data / name)
    shutil.copytree(pick_assets / "models", data / "models", dirs_exist_ok=True)
    return data


@pytest.fixture
def model(pick_data):
    from services.vision.models import ModelLibrary

    return ModelLibrary(pick_data / "models").get(MODEL)


@pytest.fixture
def calibration(pick_data):
    from services.pick.cell_calibration import load_cell_calibration

    return load_cell_calibration(Settings().calibration)


@pytest.fixture
def console(qtbot, start_console, pick_data):
    """A console on ``sim_cell`` with fast motions, both links up and the model listed."""
    c = start_console(fast_settings(**{"camera.max_fps": 30.0}))
    qtbot.waitUntil(lambda: c.robot.state == "connected" and c.gripper.state == "connected"
                    and MODEL in c.pick.panel.pick_buttons, timeout=10000)
    return c


def make_cell(settings, sim, calibration, model):
    from app.headless_pick import HeadlessCell

    cell = HeadlessCell(settings, sim, calibration, [model])
    cell.wait_ready()
    return cell


@pytest.fixture
def cell(qapp, sim_cell, calibration, model):
    c = make_cell(fast_settings(), sim_cell, calibration, model)
    try:
        yield c
    finally:
        c.close()
