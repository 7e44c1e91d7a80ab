"""Lint contract: the measurement engine never imports Qt."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import app.core

QT = ("PySide6", "PyQt5", "PyQt6", "pyqtgraph", "superqt", "qtpy", "shiboken6")
CORE = Path(app.core.__file__).parent


def test_no_qt_import_statements():
    bad = []
    for f in CORE.rglob("*.py"):
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            bad += [f"{f.relative_to(CORE)}: {n}" for n in names if n.split(".")[0] in QT]
    assert not bad, bad


def test_core_imports_without_qt_installed():
    """Import every core module with Qt made unimportable."""
    mods = sorted("app.core." + ".".join(p.relative_to(CORE).with_suffix("").parts)
                  for p in CORE.rglob("*.py") if p.name != "__init__.py")
    code = ("import sys\n"
            f"for q in {QT!r}: sys.modules[q] = None\n"
            f"import importlib\nfor m in {mods!r}: importlib.import_module(m)\n"
            "assert not any(k.split('.')[0] in " + repr(QT) + " and sys.modules[k] is not None for k in sys.modules)\n"
            "print('ok')\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr
