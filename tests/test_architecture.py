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
