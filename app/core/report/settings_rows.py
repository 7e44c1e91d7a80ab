"""Settings as readable key / value rows for the reports (one row per setting,
never one unbroken JSON string).

A trial's ``detect_settings`` is a list with one dict per camera and its
``track_settings`` one dict; a study has one such value per trial.  Rows
name the setting (``detection: threshold``), the value is short text; a
setting that differs between cameras says so per camera, one that differs
between trials lists its distinct values.
"""
from __future__ import annotations

import math


def value_text(v) -> str:
    """A setting value as short text: numbers with %g, lists in brackets, None as 'none'."""
    if v is None:
        return "none"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "—" if not math.isfinite(v) else f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(value_text(x) for x in v) + "]"
    if isinstance(v, dict):
        return "; ".join(f"{k} = {value_text(x)}" for k, x in v.items())
    return str(v)


def flatten(setting) -> dict[str, str]:
    """One setting value -> {key: text}.  A list of dicts (one per camera) is
    merged: a key with one value on every camera appears once, else as
    ``key (camera k)``."""
    if isinstance(setting, dict):
        return {str(k): value_text(v) for k, v in setting.items()}
    if isinstance(setting, (list, tuple)) and setting and all(isinstance(d, dict) for d in setting):
        keys = list(dict.fromkeys(k for d in setting for k in d))
        out: dict[str, str] = {}
        for k in keys:
            vals = [value_text(d.get(k)) for d in setting]
            if len(set(vals)) == 1:
                out[str(k)] = vals[0]
            else:
                for cam, v in enumerate(vals, 1):
                    out[f"{k} (camera {cam})"] = v
        return out
    if setting in (None, "", [], {}):
        return {}
    return {"": value_text(setting)}


def settings_rows(label: str, values: list, max_distinct: int = 3) -> list[list[str]]:
    """Rows ``[f"{label}: {key}", text]`` for the settings ``values`` (one per
    trial).  A key whose text differs between trials shows its distinct values
    ("a | b | c", then "… (n values)")."""
    flats = [flatten(v) for v in values]
    keys = list(dict.fromkeys(k for f in flats for k in f))
    if not keys:
        return [[label, "—"]]
    rows = []
    for k in keys:
        vals = list(dict.fromkeys(f.get(k, "—") for f in flats))
        text = " | ".join(vals[:max_distinct]) + (f" … ({len(vals)} values)" if len(vals) > max_distinct else "")
        if len(vals) > 1:
            text = f"varies by trial: {text}"
        rows.append([f"{label}: {k}" if k else label, text])
    return rows
