"""``gripsight pick MODEL --sim``: a headless cycle, teaching first when the model is new."""

from __future__ import annotations

import json
import shutil

from app.cli import main
from services.run_log import RunLog
from services.settings import save_settings
from tests.pick.conftest import fast_settings


def test_pick_sim_json_teaches_a_new_model_and_places_it(qapp, pick_data, tmp_path, capsys):
    shutil.rmtree(pick_data / "models")           # the library is empty: teach from the sim
    settings_file = save_settings(fast_settings(), tmp_path / "settings.json")
    code = main(["pick", "yellow_clip", "--sim", "--json", "--seed", "11",
                 "--place", "420", "230", "0", "--settings", str(settings_file)])
    out = capsys.readouterr().out
    doc = json.loads(out)
    assert code == 0, doc
    assert doc["taught"] is True
    assert any("ground truth" in n and "teaching only" in n for n in doc["notes"])
    assert any(n.startswith("calibration: intrinsics") for n in doc["notes"])
    assert doc["success"] and doc["placed_within_tolerance"]
    assert doc["place_mm"] == [420.0, 230.0, 0.0]
    assert doc["place_error_mm"] < 5.0
    assert len(doc["computed_position_mm"]) == 3 and len(doc["true_position_mm"]) == 3
    assert doc["summary"]["succeeded"] == 1 and doc["summary"]["cycles"] == 1
    # the fingers closed across the clip's short side: open at its width on the clip
    assert doc["true_width_mm"] == 32.0
    assert abs(doc["held_opening_mm"] - doc["true_width_mm"]) < 2.0
    assert doc["summary"]["worst_opening_over_width_mm"] == round(
        doc["held_opening_mm"] - doc["true_width_mm"], 2)
    assert (pick_data / "models").is_dir()        # the taught model was saved
    assert RunLog().count() == 1


def test_pick_without_sim_or_with_an_unknown_object_says_why(qapp, pick_data, tmp_path, capsys):
    assert main(["pick", "yellow_clip"]) == 2
    assert "only --sim" in capsys.readouterr().err
    settings_file = save_settings(fast_settings(), tmp_path / "settings.json")
    assert main(["pick", "teapot", "--sim", "--settings", str(settings_file)]) == 1
    err = capsys.readouterr().err
    assert "no model 'teapot'" in err and "yellow_clip" in err
