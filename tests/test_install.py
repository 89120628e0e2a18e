"""The wheel installs anywhere: built from the sources, installed into a fresh venv
without downloading anything (the dependencies come from this venv through a .pth
file), and ``gripsight`` runs from there, outside the checkout, with its assets."""

from __future__ import annotations

import json
import os
import select
import shutil
import site
import subprocess
import sys
import tomllib
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "app", "widgets", "services", "assets")


def _run(cmd, *, cwd, env, timeout=120):
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True,
                         timeout=timeout)
    assert res.returncode == 0, f"{cmd} exited {res.returncode}:\n{res.stdout}\n{res.stderr}"
    return res.stdout


def test_the_wheel_installed_in_a_fresh_venv_runs_gripsight_outside_the_checkout(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    src = tmp_path / "src"  # a copy: the build leaves no build/ or egg-info in the checkout
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(ROOT / name, src / name)
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation",
          "--no-index", "-q", "-w", str(tmp_path / "dist"), str(src)], cwd=tmp_path, env=env)
    (wheel,) = (tmp_path / "dist").glob("gripsight-*.whl")

    target = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(target)
    py = target / "bin" / "python"
    target_site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_path("
                             "'purelib'))"], cwd=tmp_path, env=env).strip())
    # the dependencies already installed here; a plain path line, so that this venv's
    # own .pth files (an editable gripsight among them) are not read
    (target_site / "gripsight_test_deps.pth").write_text(
        "\n".join(site.getsitepackages()) + "\n")
    _run([sys.executable, "-m", "pip", "--python", str(py), "install", "--no-deps",
          "--no-index", "-q", str(wheel)], cwd=tmp_path, env=env)

    exe = str(target / "bin" / "gripsight")
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert _run([exe, "--version"], cwd=tmp_path, env=env).strip() == f"gripsight {version}"
    assert "--image" in _run([exe, "identify", "--help"], cwd=tmp_path, env=env)
    where = _run([str(py), "-c", "import app, widgets.icons as i; print(app.__file__); "
                  "print(i.asset('gripsight.svg')); print(i.asset('gripsight.desktop'))"],
                 cwd=tmp_path, env=env).split()
    assert all(Path(p).is_relative_to(target_site) and Path(p).is_file() for p in where), where

    proc = subprocess.Popen([exe, "sim", "--ready-json", "--exit-with-parent"], cwd=tmp_path,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)
        assert ready, "gripsight sim printed no ready line in 60 s"
        ep = json.loads(proc.stdout.readline())
        assert set(ep) >= {"robot", "camera", "gripper", "control", "kinds"}
        assert ep["camera"].startswith("http://127.0.0.1:")
    finally:
        proc.terminate()
        _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
