"""C3D import (ezc3d): 3-D markers, their labels, rate and units, with gaps.

A sample is a gap (NaN) when the file marks it invalid (negative residual)
or stores NaN / all-zero coordinates; a gap is never filled here.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.core.errors import ArmcapError, InputFileError

_UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}


@dataclass
class C3DMarkers:
    path: Path
    labels: list[str]
    points_mm: np.ndarray      # (F, N, 3) mm, NaN where invalid
    rate_hz: float
    first_frame: int
    source_units: str

    def index(self, label: str) -> int:
        return self.labels.index(label)


def read_c3d(path) -> C3DMarkers:
    """Read a C3D file's 3-D points (converted to mm)."""
    path = Path(path)
    if not path.exists():
        raise InputFileError("C3D file not found", path)
    try:
        import ezc3d
        c = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises plain RuntimeError/IOError for corrupt files
        raise InputFileError(f"not a readable C3D file ({err})", path) from None
    p = c["parameters"]["POINT"]
    labels = [str(s).strip() for s in p["LABELS"]["value"]]
    units = (p.get("UNITS", {}).get("value") or ["mm"])[0].strip().lower() or "mm"
    if units not in _UNIT_TO_MM:
        raise InputFileError(f"unknown point units '{units}' in the C3D header", path)
    rate = float(p["RATE"]["value"][0])
    data = np.asarray(c["data"]["points"], dtype=float)     # (4, N, F)
    xyz = np.transpose(data[:3], (2, 1, 0)) * _UNIT_TO_MM[units]   # (F, N, 3)
    invalid = ~np.all(np.isfinite(xyz), axis=-1) | np.all(xyz == 0.0, axis=-1)
    meta = c["data"].get("meta_points", {})
    if "residuals" in meta:
        res = np.asarray(meta["residuals"], float)[0].T      # (F, N)
        if res.shape == invalid.shape:
            invalid |= res < 0
    xyz[invalid] = np.nan
    first = int(c["header"]["points"]["first_frame"])
    return C3DMarkers(path, labels[: xyz.shape[1]], xyz, rate, first, units)


def parse_marker_map(text: str, n_markers: int = 7) -> dict[int, str]:
    """'1=Sternum,2=ScapulaR1,...,7=GloveR1' -> {1: 'Sternum', ...}; every
    marker 1..n must be given once."""
    mapping: dict[int, str] = {}
    for part in [p for p in (text or "").split(",") if p.strip()]:
        if "=" not in part:
            raise ArmcapError(f"--map entry '{part}' is not NUMBER=LABEL")
        k, v = part.split("=", 1)
        try:
            num = int(k.strip())
        except ValueError:
            raise ArmcapError(f"--map entry '{part}': '{k.strip()}' is not a marker number") from None
        if not 1 <= num <= n_markers:
            raise ArmcapError(f"--map entry '{part}': markers are numbered 1..{n_markers}")
        if num in mapping:
            raise ArmcapError(f"--map gives marker {num} twice")
        mapping[num] = v.strip()
    missing = [str(k) for k in range(1, n_markers + 1) if k not in mapping]
    if missing:
        raise ArmcapError(f"--map does not say which label is marker {', '.join(missing)}")
    return mapping


def map_markers(c3d: C3DMarkers, mapping: dict[int, str]) -> np.ndarray:
    """The seven mapped markers (F, 7, 3) mm; unknown labels are named with
    the file's labels listed."""
    unknown = [f"{k}={v}" for k, v in mapping.items() if v not in c3d.labels]
    if unknown:
        raise InputFileError(f"label(s) {', '.join(unknown)} not in the file; its labels are: "
                             f"{', '.join(c3d.labels)}", c3d.path)
    idx = [c3d.index(mapping[k]) for k in sorted(mapping)]
    return c3d.points_mm[:, idx, :]
