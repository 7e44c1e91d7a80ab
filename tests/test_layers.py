"""The house's rules, checked on the code itself: the import-linter contracts
in pyproject.toml (the app's layers, the engine's stages in order, no Qt in
the engine, no import cycle), and the rules a linter does not know (no private
name imported across files, no module that is only a re-export, no issue
numbers in the code, one file-name rule in the widgets)."""
from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
APP = ROOT / "app"
LINT = Path(sys.executable).with_name("lint-imports")


def _lint(tree: Path) -> subprocess.CompletedProcess:
    """lint-imports run on the ``app`` package under ``tree`` with the project's contracts."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    return subprocess.run([str(LINT), "--config", str(tree / "pyproject.toml"), "--no-cache"], cwd=tree,
                          env=env, capture_output=True, text=True, timeout=120)


def _copy(tmp_path: Path) -> Path:
    tree = tmp_path / "tree"
    shutil.copytree(APP, tree / "app", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tree / "pyproject.toml")
    return tree


def _modules():
    for p in sorted(APP.rglob("*.py")):
        yield p, ast.parse(p.read_text(encoding="utf-8"))


pytestmark = pytest.mark.skipif(not LINT.exists(), reason="import-linter is not installed (pip install -e .[test])")


def test_the_contracts_hold_on_the_tree():
    r = _lint(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "4 kept, 0 broken" in r.stdout


@pytest.mark.parametrize("module, line, contract", [
    # an upward import between stages: calibration reading the pipeline
    ("app/core/calib/dlt.py", "from app.core.pipeline import process  # noqa", "The engine's stages"),
    # a cycle inside one stage: the video source importing its prober, which imports it
    ("app/core/video/source.py", "from app.core.video import probe  # noqa", "No import cycle"),
    # the engine importing Qt
    ("app/core/kinematics/euler.py", "import PySide6.QtCore  # noqa", "never imports Qt"),
    # the workbench reaching up into the widgets
    ("app/workbench/time_axis.py", "from app.widgets import plots  # noqa", "The app's layers"),
])
def test_a_broken_rule_fails_the_contracts(tmp_path, module, line, contract):
    tree = _copy(tmp_path)
    path = tree / module
    src = path.read_text(encoding="utf-8")
    lines = src.split("\n")
    at = max(n.end_lineno for n in ast.parse(src).body if isinstance(n, (ast.Import, ast.ImportFrom)))
    lines.insert(at, line)
    path.write_text("\n".join(lines), encoding="utf-8")
    r = _lint(tree)
    assert r.returncode != 0, r.stdout
    broken = r.stdout.split("Broken contracts", 1)[-1]
    assert contract in broken, r.stdout


def test_no_private_name_is_imported_across_files():
    found = []
    for p, t in _modules():
        for n in ast.walk(t):
            if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("app"):
                found += [f"{p.relative_to(ROOT)}:{n.lineno} {n.module}.{a.name}" for a in n.names
                          if a.name.startswith("_") and not a.name.startswith("__")]
    assert not found, found


def test_no_module_imports_a_name_through_another_that_only_imports_it():
    """Each name is imported from the module that defines it (no re-export shims)."""
    defined, imported = {}, {}
    for p, t in _modules():
        mod = ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        d, im = set(), {}
        for n in t.body:
            if isinstance(n, (ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
                d.add(n.name)
            elif isinstance(n, (ast.Assign, ast.AnnAssign)):
                for tg in (n.targets if isinstance(n, ast.Assign) else [n.target]):
                    d |= {x.id for x in ast.walk(tg) if isinstance(x, ast.Name)}
            elif isinstance(n, ast.ImportFrom) and (n.module or "").startswith("app"):
                im.update({a.asname or a.name: n.module for a in n.names})
        defined[mod], imported[mod] = d, im
    through = []
    for p, t in _modules():
        for n in ast.walk(t):
            if isinstance(n, ast.ImportFrom) and n.module in defined:
                for a in n.names:
                    if f"{n.module}.{a.name}" in defined:
                        continue                      # a submodule
                    if a.name not in defined[n.module] and a.name in imported[n.module]:
                        through.append(f"{p.relative_to(ROOT)}:{n.lineno} {a.name} via {n.module}")
    assert not through, through


def test_the_code_never_cites_issue_numbers():
    pat = re.compile(r"\bissues? \d+|\(issue\b|issue \d+'s|\bissue:", re.IGNORECASE)
    hits = [f"{p.relative_to(ROOT)}:{i}" for p in sorted(APP.rglob("*.py"))
            for i, line in enumerate(p.read_text(encoding="utf-8").split("\n"), 1) if pat.search(line)]
    assert not hits, hits


def test_the_engine_reads_as_its_stages():
    core = APP / "core"
    loose = sorted(p.name for p in core.glob("*.py") if p.name != "__init__.py")
    assert len(loose) <= 4, loose
    stages = {p.name for p in core.iterdir() if (p / "__init__.py").is_file()}
    assert {"calib", "video", "sync", "detect", "ident", "kinematics", "study", "formats", "pipeline"} <= stages
    for s in stages:
        doc = ast.get_docstring(ast.parse((core / s / "__init__.py").read_text(encoding="utf-8")))
        assert doc and len(doc) > 80, f"app/core/{s}/__init__.py says what goes in and what comes out"


def test_one_file_name_rule_no_qt_prefix():
    assert not sorted(p.name for p in APP.rglob("qt_*.py"))
