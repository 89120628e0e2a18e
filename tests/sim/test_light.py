"""The simulated cell's light: exposure, white balance (K or gains), light colour, AWB
drift; set at start and through the control port; and the plain blocks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.sim.cell import Cell
from services.sim.control import handle_line
from services.sim.light import Light, LightError
from services.sim.render import Renderer
from services.sim.world import PLAIN_BLOCKS, World, default_intrinsics, home_camera_pose


def test_white_balance_and_light_colour_as_gains():
    assert Light().gains_at(0.0).tolist() == [1.0, 1.0, 1.0]
    warm = Light(white_balance_k=3200.0).gains_at(0.0)   # camera set for tungsten, daylight
    assert warm.max() == pytest.approx(1.0) and warm[0] > warm[1] > warm[2]  # bluer
    cool = Light(white_balance_k=7500.0).gains_at(0.0)
    assert cool[2] > cool[1] > cool[0]                   # redder
    # a light of 3200 K seen by a camera balanced for it is neutral again
    assert np.allclose(Light(light_k=3200.0, white_balance_k=3200.0).gains_at(0.0), 1.0)
    assert Light(exposure=1.4, gains=(1.1, 1.0, 0.9)).gains_at(0.0).tolist() == \
        pytest.approx([1.54, 1.4, 1.26])
    drift = np.array([Light(awb_drift=0.06).gains_at(t) for t in np.linspace(0, 300, 200)])
    assert np.abs(drift - 1).max() <= 0.06 and np.abs(drift - 1).max() > 0.03
    assert np.abs(np.diff(drift, axis=0)).max() < 0.01   # slow: 1.5 s steps move < 1 %
    for bad in ({"exposure": 0.0}, {"white_balance_k": 100.0}, {"gains": (1, 2)},
                {"awb_drift": float("nan")}):
        with pytest.raises(LightError):
            Light(**bad)


def test_renderer_applies_gains_before_noise_and_clips():
    r = Renderer(default_intrinsics(), noise_sigma=0.0)
    w = World.random(1)
    base = r.render(w, home_camera_pose()).astype(float)
    lit = r.render(w, home_camera_pose(), gains=(0.5, 1.0, 2.0)).astype(float)
    assert np.allclose(lit[..., 0], base[..., 0] * 0.5, atol=1.0)
    assert np.allclose(lit[..., 2], np.minimum(base[..., 2] * 2.0, 255), atol=1.0)


def test_plain_blocks_join_only_when_asked_and_leave_the_others_in_place():
    for seed in (1000, 1001, 2000):
        a, b = World.random(seed), World.random(seed, plain_blocks=True)
        assert not any(o.name in PLAIN_BLOCKS for o in a.objects)
        assert [(o.name, o.x, o.y, o.yaw_deg) for o in a.objects] == \
            [(o.name, o.x, o.y, o.yaw_deg) for o in b.objects[:len(a.objects)]]
        assert [o.name for o in b.objects[len(a.objects):]] == list(PLAIN_BLOCKS)
    tex = World.random(1, plain_blocks=True).get("plain_block").texture
    assert tex.std(axis=(0, 1)).max() < 3.0               # plain: no print


def test_control_port_sets_the_light_and_plain_scenes():
    with Cell(5, light=Light(exposure=0.8)) as cell:
        def cmd(**req):
            return handle_line(cell, json.dumps(req).encode())
        r = cmd(cmd="light")
        assert r["ok"] and r["light"]["exposure"] == 0.8
        r = cmd(cmd="light", white_balance_k=3200, awb_drift=0.05)
        assert r["ok"] and r["channel_gains_bgr"][0] > r["channel_gains_bgr"][2]
        assert cell.truth()["light"]["white_balance_k"] == 3200
        assert cmd(cmd="light", white_balance_k=None)["light"]["white_balance_k"] is None
        bad = cmd(cmd="light", exposure=-1)
        assert not bad["ok"] and "exposure" in bad["error"]
        bad = cmd(cmd="light", colour=3)
        assert not bad["ok"] and "unknown" in bad["error"]
        assert cmd(cmd="scene", seed=3, plain_blocks=True)["ok"]
        assert {"plain_block", "plain_white_block"} <= {o["name"] for o in cell.truth()["objects"]}
        assert cmd(cmd="scene", seed=3)["ok"]   # the cell's default: none
        assert not {"plain_block"} & {o["name"] for o in cell.truth()["objects"]}
