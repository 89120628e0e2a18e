"""Layer rules that import-linter cannot state (it cannot name a sub-module of PySide6)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


def test_services_use_no_qtwidgets_or_qtgui():
    bad = {}
    for path in (ROOT / "services").rglob("*.py"):
        hits = {m for m in _imports(path)
                if m.startswith(("PySide6.QtWidgets", "PySide6.QtGui"))}
        if hits:
            bad[str(path.relative_to(ROOT))] = sorted(hits)
    assert not bad, f"services must not use QtWidgets/QtGui: {bad}"


def test_the_rule_sees_a_violation(tmp_path):
    f = tmp_path / "x.py"
    f.write_text("from PySide6.QtWidgets import QLabel\n")
    assert "PySide6.QtWidgets.QLabel" in _imports(f)


def _defined(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    return {n.name for n in tree.body if isinstance(n, ast.FunctionDef | ast.ClassDef)}


def test_app_holds_only_the_cli_the_composition_root_wiring_and_command_modules():
    """``app/`` only wires: each module is the CLI table, a command module of that
    table (it defines its arguments and its run), the composition root, or a
    ``*_wiring`` module that builds views (it imports widgets) or devices (it imports
    the link factories: the headless cell's wiring). Computation lives in ``services``."""
    from app.cli import COMMANDS

    commands = {mod.split(".")[1]: name for name, (mod, _) in COMMANDS.items()
                if mod.startswith("app.")}
    assert not [p for p in (ROOT / "app").iterdir() if p.is_dir() and p.name != "__pycache__"]
    bad = {}
    for path in sorted((ROOT / "app").glob("*.py")):
        stem = path.stem
        if stem in ("__init__", "__main__", "cli"):
            continue
        if stem in commands:
            names = _defined(path)
            if not ({"run", "add_arguments"} <= names or any(
                    n.startswith("run_") for n in names)):
                bad[stem] = "a command module without add_arguments/run"
        elif stem == "composition" or stem.endswith("_wiring"):
            if not any(m.startswith(("widgets", "services.links")) for m in _imports(path)):
                bad[stem] = "a wiring module that builds no view and no device"
        else:
            bad[stem] = "neither a command, the composition root nor a wiring module"
    assert not bad, f"app/ only wires and commands; move computation to services: {bad}"
