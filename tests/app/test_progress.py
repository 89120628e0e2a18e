"""Progress on a terminal: the reporter itself, and ``gripsight calibrate`` in a real
pseudo-terminal (progress on the terminal; ``--json`` keeps standard output clean JSON)."""

from __future__ import annotations

import io
import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

from services.progress import Progress, format_duration

ROOT = Path(__file__).resolve().parents[2]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_the_line_counts_items_successes_the_step_and_the_time_left():
    t = [0.0]
    out = _Tty()
    p = Progress(4, what="cycle", stream=out, clock=lambda: t[0], min_interval_s=0.0)
    p.start_item()
    p.step("identify 1")
    t[0] = 10.0
    p.finish_item(ok=True)
    p.start_item()
    t[0] = 14.0
    p.step("grip")
    line = p.line()
    assert line.startswith("cycle 2 of 4 | 1 ok | grip | 14 s elapsed")
    assert "about 26 s left" in line  # 3 cycles of 10 s to go, 4 s of this one done
    t[0] = 20.0
    p.finish_item(ok=False)
    assert "2 of 4 | 1 ok, 1 failed" in p.line()
    p.close()
    text = out.getvalue()
    assert text.count("\r") >= 4 and text.endswith("\n")


def test_nothing_is_written_when_the_stream_is_no_terminal():
    out = io.StringIO()
    p = Progress(3, stream=out)
    p.start_item()
    p.step("approach")
    p.finish_item(ok=True)
    p.close()
    assert not p.enabled and out.getvalue() == ""


def test_durations_read_as_an_operator_expects():
    assert [format_duration(s) for s in (4.2, 65, 3725)] == ["4 s", "1 min 05 s", "1 h 02 min"]


def _run_on_a_terminal(args, tmp_path, *, stdout_pipe: bool):
    """Run the CLI with stderr (and stdout unless ``stdout_pipe``) on a pseudo-terminal."""
    master, slave = pty.openpty()
    env = dict(os.environ, PYTHONPATH=str(ROOT), GRIPSIGHT_DATA_DIR=str(tmp_path / "data"),
               GRIPSIGHT_CONFIG_DIR=str(tmp_path / "config"))
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", *args], cwd=ROOT, env=env,
                            stdin=subprocess.DEVNULL, stderr=slave,
                            stdout=subprocess.PIPE if stdout_pipe else slave)
    os.close(slave)
    seen = b""
    end = time.monotonic() + 120
    while time.monotonic() < end:
        r, _, _ = select.select([master], [], [], 0.2)
        if r:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                break
            if not chunk:
                break
            seen += chunk
        elif proc.poll() is not None:
            break
    out = proc.stdout.read() if stdout_pipe else b""
    proc.wait(30)
    os.close(master)
    return proc.returncode, seen.decode("utf-8", "replace"), out.decode()


def test_calibrate_shows_progress_on_a_terminal_and_keeps_json_clean(tmp_path):
    # standard error is a terminal, standard output a pipe: the progress goes to the
    # terminal, the JSON document alone to standard output
    args = ["calibrate", "--sim", "--views", "12", "--out", str(tmp_path), "--json"]
    code, terminal, stdout = _run_on_a_terminal(args, tmp_path, stdout_pipe=True)
    assert code == 0, terminal
    assert "view 12 of 12 | 12 ok" in terminal and "calibrating (pass 2)" in terminal
    assert "\r" in terminal  # redrawn in place
    doc = json.loads(stdout)  # nothing but the JSON document
    assert "files" in doc and "view 1 of" not in stdout
