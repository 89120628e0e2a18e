"""``gripsight teach`` and ``gripsight identify``: the headless path a script uses."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import cv2
import pytest

from app.cli import main
from services import paths
from tests.vision import synthetic

ROI = "245,200,150,80"


@pytest.fixture
def images(tmp_path):
    yellow = synthetic.tint(synthetic.print_pattern(1), synthetic.YELLOW)
    white = synthetic.tint(synthetic.print_pattern(1), synthetic.WHITE)
    teach_img = synthetic.scene([(yellow, (319.5, 239.5), 0.0)], seed=5)
    scene = synthetic.scene([(yellow, (160, 330), 75.0), (white, (450, 150), 300.0)], seed=21)
    out = {"teach": tmp_path / "teach.png", "scene": tmp_path / "scene.png"}
    cv2.imwrite(str(out["teach"]), teach_img)
    cv2.imwrite(str(out["scene"]), scene)
    return out


def _teach(images, lib, *extra, name="yellow"):
    return main(["teach", "--image", str(images["teach"]), "--roi", ROI, "--name", name,
                 "--library", str(lib), "--detector", "SIFT", *extra])


def _one_line_error(capsys, *words):
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


def test_teach_then_identify_prints_accepted_and_rejected(images, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert _teach(images, lib) == 0
    out = capsys.readouterr().out
    assert "taught 'yellow'" in out and "SIFT keypoints" in out
    assert (lib / "yellow" / "model.json").is_file()

    assert main(["identify", "--image", str(images["scene"]), "--library", str(lib)]) == 0
    text = capsys.readouterr().out
    assert "yellow #" in text and "ACCEPTED" in text and "rejected (wrong colour)" in text

    assert main(["identify", "--image", str(images["scene"]), "--library", str(lib),
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["detector"] == "SIFT"   # the detector the model was taught with
    acc = [d for d in data["detections"] if d["accepted"]]
    assert len(acc) == 1 and abs(acc[0]["centre"][0] - 160) < 2 and abs(acc[0]["centre"][1] - 330) < 2
    assert abs(acc[0]["angle_deg"] - 75.0) < 1.5
    rej = [d for d in data["detections"] if not d["accepted"]]
    assert any(d["reason"] == "wrong colour" and abs(d["centre"][0] - 450) < 2 for d in rej)
    assert set(data["timings_ms"]) == {"detect", "match", "homography", "colour"}


def test_default_library_and_settings_thresholds(images, capsys):
    assert main(["teach", "--image", str(images["teach"]), "--roi", ROI, "--name", "y",
                 "--detector", "sift", "--force-n", "3.5"]) == 0
    meta = json.loads((paths.library_dir() / "y" / "model.json").read_text())
    assert meta["grip_force_n"] == 3.5
    assert meta["thresholds"] == {"min_inliers": 12, "min_colour_score": 120.0, "ratio": 0.75}


def test_reteach_needs_replace(images, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert _teach(images, lib) == 0
    assert _teach(images, lib) == 1
    _one_line_error(capsys, "already exists")
    assert _teach(images, lib, "--replace") == 0


@pytest.mark.parametrize("roi, words", [
    ("10,10,0,20", ["empty"]),
    ("600,400,100,100", ["not inside", "640x480"]),
    ("10,10,100,60", ["keypoints", "at least 24"]),
])
def test_bad_roi_saves_nothing(images, tmp_path, capsys, roi, words):
    lib = tmp_path / "lib"
    rc = main(["teach", "--image", str(images["teach"]), "--roi", roi, "--name", "x",
               "--library", str(lib), "--detector", "SIFT"])
    assert rc == 1
    _one_line_error(capsys, "gripsight teach: error:", *words)
    assert not lib.exists() or not any(lib.iterdir())


def test_unreadable_images(images, tmp_path, capsys):
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG nope")
    assert main(["teach", "--image", str(tmp_path / "missing.png"), "--roi", ROI, "--name",
                 "x", "--library", str(tmp_path / "lib")]) == 1
    _one_line_error(capsys, "missing.png", "does not exist")
    assert _teach({"teach": junk}, tmp_path / "lib") == 1
    _one_line_error(capsys, "junk.png")
    assert main(["identify", "--image", str(junk), "--library", str(tmp_path / "lib")]) == 1
    _one_line_error(capsys, "junk.png")


def test_corrupt_model_is_skipped_by_name(images, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert _teach(images, lib) == 0
    assert _teach(images, lib, name="broken") == 0
    (lib / "broken" / "model.json").write_text("{")
    capsys.readouterr()
    assert main(["identify", "--image", str(images["scene"]), "--library", str(lib),
                 "--json"]) == 0
    cap = capsys.readouterr()
    assert str(lib / "broken" / "model.json") in cap.err
    models = {d["model"] for d in json.loads(cap.out)["detections"]}
    assert models == {"yellow"}


def test_model_selection(images, tmp_path, capsys):
    lib = tmp_path / "lib"
    assert _teach(images, lib) == 0
    assert _teach(images, lib, name="other") == 0
    capsys.readouterr()
    assert main(["identify", "--image", str(images["scene"]), "--library", str(lib),
                 "--model", "other", "--json"]) == 0
    assert {d["model"] for d in json.loads(capsys.readouterr().out)["detections"]} == {"other"}
    assert main(["identify", "--image", str(images["scene"]), "--library", str(lib),
                 "--model", "nope"]) == 1
    _one_line_error(capsys, "no model named 'nope'", "other", "yellow")
    assert main(["identify", "--image", str(images["scene"]), "--library",
                 str(tmp_path / "empty")]) == 1
    _one_line_error(capsys, "no model")


def test_real_command_line_default_detector(images, tmp_path):
    """The installed entry point, with the settings' default detector (SURF)."""
    exe = os.path.join(os.path.dirname(sys.executable), "gripsight")
    lib = tmp_path / "lib"
    r = subprocess.run([exe, "teach", "--image", str(images["teach"]), "--roi", ROI,
                        "--name", "yellow", "--library", str(lib)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "SURF keypoints" in r.stdout, r.stderr
    r = subprocess.run([exe, "identify", "--image", str(images["scene"]), "--library",
                        str(lib), "--json"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    data = json.loads(r.stdout)
    assert data["detector"] == "SURF"
    assert [d["model"] for d in data["detections"] if d["accepted"]] == ["yellow"]
    r = subprocess.run([exe, "teach", "--image", str(tmp_path / "none.png"), "--roi", ROI,
                        "--name", "z", "--library", str(lib)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0
