"""Shared fixtures: paths of the reference data beside the repository."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

REPO = Path(__file__).resolve().parents[1]


def _shared() -> Path:
    for cand in (REPO.parent / "shared", REPO.parent.parent / "shared", Path("/work/shared")):
        if (cand / "data").is_dir():
            return cand
    return REPO.parent / "shared"


SHARED = _shared()
DATA = SHARED / "data"


@pytest.fixture(scope="session")
def cube_dir() -> Path:
    d = DATA / "dlt-cube"
    if not d.is_dir():
        pytest.skip("shared reference data not found")
    return d


@pytest.fixture(scope="session")
def racing_c3d() -> Path:
    p = DATA / "c3d" / "kinematics_racing_full.c3d"
    if not p.exists():
        pytest.skip("shared reference data not found")
    return p
