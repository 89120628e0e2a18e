import json
import subprocess
import sys

from app.cli import build_parser, main
from app.console import display_problem
from services.settings import Settings, load_settings, save_settings, with_value


def test_no_display_is_one_line_naming_the_alternatives():
    msg = display_problem({"PATH": "/usr/bin"}, "linux")
    assert msg is not None and "\n" not in msg
    assert "DISPLAY" in msg and "xvfb-run" in msg and "--sim" in msg


def test_offscreen_and_other_platforms_need_no_display():
    assert display_problem({"QT_QPA_PLATFORM": "offscreen"}, "linux") is None
    assert display_problem({}, "darwin") is None


def test_console_without_display_exits_cleanly_with_the_message():
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp"}
    r = subprocess.run([sys.executable, "-m", "app", "console"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().startswith("gripsight: no display found")
    assert "Traceback" not in r.stderr


def test_help_lists_the_available_commands(capsys):
    parser = build_parser()
    text = parser.format_help()
    assert "console" in text and "screenshot" in text


def test_unknown_robot_address_is_rejected_clearly(capsys):
    try:
        main(["console", "--robot", "nonsense"])
    except SystemExit as exc:
        assert "HOST:PORT" in str(exc)
    else:  # pragma: no cover - the console must not start
        raise AssertionError("a malformed --robot must not start the console")


def test_malformed_settings_file_keeps_defaults_and_names_the_problem(tmp_path):
    bad = tmp_path / "settings.json"
    bad.write_text("{ this is not json")
    s, problems = load_settings(bad)
    assert s == Settings()
    assert len(problems) == 1 and str(bad) in problems[0]
    bad.write_text(json.dumps({"robot": {"max_speed_mm_s": "fast", "port": 5000}}))
    s, problems = load_settings(bad)
    assert s.robot.port == 5000 and s.robot.max_speed_mm_s == Settings().robot.max_speed_mm_s
    assert any("robot.max_speed_mm_s" in p and "'fast'" in p for p in problems)


def test_settings_round_trip_atomically(tmp_path):
    s = with_value(Settings(), "pick.baseline_mm", 55.0)
    path = save_settings(s, tmp_path / "cfg" / "settings.json")
    assert load_settings(path) == (s, [])
    assert [p.name for p in path.parent.iterdir()] == ["settings.json"]
