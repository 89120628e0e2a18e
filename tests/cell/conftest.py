"""Fixtures of the cell-service tests: a real ``gripsight serve --sim`` process on a free
loopback port, with the pick tests' calibration and taught yellow clip, and asyncua
clients over loopback."""

from __future__ import annotations

import asyncio
import os
import shutil
import time

import pytest

from services.settings import save_settings
from tests.pick import conftest as _pick
from tests.pick.conftest import fast_settings

# the session's calibration and taught clip, copied into a test's data dir (fixtures)
pick_assets, pick_data = _pick.pick_assets, _pick.pick_data
NS = "urn:gripsight:cell"
#: a Pick answers when the cycle ends: the client's request timeout and its
#: keep-alive probe must outlast it (docs/opcua.md)
CLIENT_KW = {"timeout": 120, "watchdog_intervall": 120}


def serve_env(root, pick_assets, **settings_overrides) -> dict:
    """GRIPSIGHT_* dirs under ``root`` holding the calibration and model; a settings file."""
    data, config = root / "data", root / "config"
    data.mkdir(parents=True, exist_ok=True)
    for name in ("camera.yaml", "hand_eye.yaml"):
        shutil.copy(pick_assets / name, data / name)
    shutil.copytree(pick_assets / "models", data / "models", dirs_exist_ok=True)
    save_settings(fast_settings(**settings_overrides), config / "settings.json")
    return dict(os.environ, GRIPSIGHT_DATA_DIR=str(data), GRIPSIGHT_CONFIG_DIR=str(config))


def start_serve(tmp, pick_assets, *args, **settings_overrides):
    from services.cell.process import CellProcess

    env = serve_env(tmp, pick_assets, **settings_overrides)
    return CellProcess.start("--sim", "--seed", "3", "--endpoint", "opc.tcp://127.0.0.1:0", *args,
                             env=env, log_path=tmp / "serve.log", timeout_s=240.0)


@pytest.fixture(scope="module")
def served(tmp_path_factory, pick_assets):
    """One ``gripsight serve --sim`` for the module's tests (the last one may end it)."""
    cell = start_serve(tmp_path_factory.mktemp("serve"), pick_assets)
    try:
        yield cell
    finally:
        cell.terminate()


async def cell_node(client):
    """(namespace index, the Gripsight object), found by browse name."""
    idx = await client.get_namespace_index(NS)
    return idx, await client.nodes.objects.get_child(f"{idx}:Gripsight")


async def wait_operational(root, idx, timeout_s: float = 60.0) -> None:
    """Until ``State`` reads Operational (the links may still be coming up on a busy machine)."""
    state = await root.get_child(f"{idx}:State")
    t0 = time.monotonic()
    while (s := await state.read_value()) != "Operational":
        assert time.monotonic() - t0 < timeout_s, f"State {s} after {timeout_s:g} s"
        await asyncio.sleep(0.2)


def run(coro):
    return asyncio.run(coro)
