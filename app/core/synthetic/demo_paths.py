"""Where the demo study lives and whether it is ready - light to import (no numpy, no
engine), so ``armcap gui`` can tell at once whether the demo's first trial must be made
and start making it (app/cli/demo_first.py) before the rest of the program loads."""
from __future__ import annotations

import json
from pathlib import Path

from app import __version__

DEMO_VERSION = "demo-v1"


def demo_cache_dir(seed: int = 0, n_subjects: int = 3) -> Path:
    """Where :func:`app.core.synthetic.demo.ensure_demo` keeps the demo: ``<user data dir>/armcap/demo-v1-<seed>-<n>``."""
    import platformdirs
    return Path(platformdirs.user_data_dir("armcap", appauthor=False)) / f"{DEMO_VERSION}-{seed}-{n_subjects}"


def is_complete(out_dir) -> bool:
    """True when ``out_dir/raw`` holds a whole demo (completion marker written last, files present)."""
    raw = Path(out_dir) / "raw"
    try:
        mark = json.loads((raw / ".complete").read_text())
        man = json.loads((raw / "demo.json").read_text())
    except (OSError, ValueError):
        return False
    if mark.get("version") != DEMO_VERSION or mark.get("takes") != len(man.get("takes", [])):
        return False
    for take in man["takes"]:
        for rel in [*take["videos"], take["seeds"], take["truth"], take["take_file"]]:
            if not (raw / rel).is_file():
                return False
    return True


#: The engine's stages whose code makes a processed trial (app/core/<stage>/).
ENGINE_STAGES = ("calib", "video", "sync", "detect", "kinematics", "ident", "study", "formats", "pipeline")


def processing_stamp() -> str:
    """Version and a digest of the engine code that makes the results, so a
    cached demo is processed again after the engine changes."""
    import hashlib
    h = hashlib.sha1()
    core = Path(__file__).resolve().parents[1]
    for stage in ENGINE_STAGES:
        for f in sorted((core / stage).rglob("*.py")):
            h.update(f.relative_to(core).as_posix().encode())
            h.update(f.read_bytes())
    return f"{__version__} {h.hexdigest()[:12]}"


def processed_demo(n_subjects: int = 3, seed: int = 0) -> Path | None:
    """The demo study folder when it is generated and processed by this engine, else None."""
    root = demo_cache_dir(seed, n_subjects)
    stamp = root / ".processed"
    if is_complete(root) and (root / "study.json").exists() and stamp.exists() \
            and stamp.read_text().strip() == processing_stamp():
        return root
    return None


#: The demo take the workbench shows first, and the standard take it needs (initial deviation).
FIRST_TAKES = ("S01/drinking/1",)


def first_trial_dir(n_subjects: int = 3, seed: int = 0) -> Path:
    """Where :func:`app.core.pipeline.demo.ensure_first_trial` keeps its small study (beside the demo)."""
    root = demo_cache_dir(seed, n_subjects)
    return root.parent / f"{root.name}-first"
