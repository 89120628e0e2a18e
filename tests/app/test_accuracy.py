"""``gripsight accuracy`` and ``gripsight calibrate --sim`` on the in-process simulated cell."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from services import paths
from services.accuracy import MAX_MEAN_ABS_MM, MAX_RELATIVE_ERROR, _relative, run_experiment
from services.sim.world import DEFAULT_MOUNT, default_intrinsics
from services.vision.calibration import load_camera_calibration, load_hand_eye


def test_relative_error_uses_the_distance_for_axes_near_zero():
    truth = np.array([[100.0, -5.0, 300.0], [120.0, 8.0, 400.0]])
    err = np.array([[1.0, 1.0, 3.0], [-1.2, 0.5, -2.0]])
    dist = np.linalg.norm(truth, axis=1)
    rel, used = _relative(err, truth, dist)
    assert used == ["|true|", "distance to camera", "|true|"]
    assert rel[:, 0] == pytest.approx([0.01, 0.01])
    assert rel[:, 1] == pytest.approx(np.abs(err[:, 1]) / dist)
    assert rel[:, 2] == pytest.approx([0.01, 0.005])
    # one sign but small against the distance: distance too
    rel, used = _relative(err, np.array([[100.0, 20.0, 300.0], [120.0, 25.0, 400.0]]), dist)
    assert used[1] == "distance to camera"


@pytest.fixture(scope="module")
def report():
    return run_experiment(seed=3, baseline_mm=80.0, positions=3, depths=(250.0, 450.0),
                          calibration_views=12)


def test_experiment_with_identified_centres(report):
    assert report["centres"] == "identify"
    runs = {r["name"]: r for r in report["runs"]}
    for name in ("paper", "general"):
        run = runs[name]
        assert run["failed"] == 0, [p.get("error") for p in run["positions"]]
        for frame in ("camera", "base"):
            s = run[frame]
            assert max(s["max_relative_error"].values()) < MAX_RELATIVE_ERROR, s
            assert s["mean_abs_3d_mm"] < MAX_MEAN_ABS_MM, s
        assert run["met"]
        for p in run["positions"]:
            assert max(p["centre_error_px"]) < 1.5      # identification found the clip
            assert len(p["camera_mm"]) == 3 and len(p["base_mm"]) == 3
    # the nominal model on the imperfect move is biased; the reached poses fix it
    contrast = runs["paper_on_imperfect_move"]
    assert contrast["base"]["mean_abs_3d_mm"] > 3 * runs["general"]["base"]["mean_abs_3d_mm"]
    assert not contrast["has_target"]
    assert runs["general"]["positions"][0]["baseline_mm"] == pytest.approx(80.8, abs=0.05)
    cal = report["calibration"]["vs_simulator_truth"]
    assert abs(cal["fx_error_pct"]) < 0.5 and cal["mount_translation_error_mm"] < 2.0


def test_accuracy_cli_table_json_and_check(capsys):
    args = ["accuracy", "--positions", "2", "--centres", "truth", "--baseline", "80",
            "--calibration-views", "10"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "== paper: binocular, move exact D along camera x" in out
    assert "== general: triangulation, move imperfect (reached pose used)" in out
    assert "distance to the camera for axes marked *" in out
    assert out.count("max relative error:") == 6
    assert main([*args, "--json", "--check"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rep["runs"]] == ["paper", "general", "paper_on_imperfect_move"]
    assert rep["runs"][0]["camera"]["normalised_by"]["Y"] == "distance to camera"
    assert all(r["met"] for r in rep["runs"] if r["has_target"])
    assert main(["accuracy", "--positions", "1"]) == 2
    assert "--positions must be >= 2" in capsys.readouterr().out


def test_calibrate_cli_saves_usable_files(tmp_path, capsys):
    assert main(["calibrate", "--sim", "--views", "12", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "RMS reprojection" in out and "translation spread" in out
    cam = load_camera_calibration(tmp_path / "camera.yaml")
    assert abs(cam.intrinsics.fx / default_intrinsics().fx - 1) < 0.005
    assert cam.rms_px < 0.5
    he = load_hand_eye(tmp_path / "hand_eye.yaml")
    assert np.linalg.norm(he.T_flange_cam[:3, 3] - DEFAULT_MOUNT[:3, 3]) < 2.0


def test_calibrate_cli_default_location_and_refusals(capsys):
    assert main(["calibrate"]) == 2
    assert "only --sim" in capsys.readouterr().out
    assert main(["calibrate", "--sim", "--views", "3"]) == 2
    assert "--views must be >= 5" in capsys.readouterr().out
    assert main(["calibrate", "--sim", "--views", "10", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["files"] == [str(paths.intrinsics_path()), str(paths.hand_eye_path())]
    assert paths.intrinsics_path().is_file() and paths.hand_eye_path().is_file()


def test_accuracy_plot_draws_every_run_into_a_png(tmp_path, capsys):
    import cv2

    out = tmp_path / "accuracy.png"
    assert main(["accuracy", "--positions", "2", "--centres", "truth", "--baseline", "80",
                 "--calibration-views", "10", "--plot", str(out)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == 1000
    for rgb in ("1565c0", "2e7d32", "c62828"):  # the three runs' curves
        bgr = np.array([int(rgb[i:i + 2], 16) for i in (4, 2, 0)])
        assert (np.abs(img.astype(int) - bgr).sum(axis=2) < 30).sum() > 100, rgb
