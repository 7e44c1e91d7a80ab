"""Reading armcap's JSON files with messages that name the file and the fault."""
from __future__ import annotations

import json
from pathlib import Path

from app.core.errors import InputFileError


def read_json(path, what: str, kind: str | None = None) -> dict:
    """A JSON object from ``path`` with a clear error when missing, truncated
    or of the wrong kind."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")     # a byte-order mark is no fault
    except FileNotFoundError:
        raise InputFileError(f"{what} file not found", path) from None
    except IsADirectoryError:
        raise InputFileError(f"is a folder, not a {what} file", path) from None
    except UnicodeDecodeError as err:
        raise InputFileError(f"not a text file (byte {err.start} is not UTF-8): not an armcap {what} file "
                             "(JSON)", path) from None
    except OSError as err:
        raise InputFileError(f"cannot read {what} file ({err.strerror})", path) from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise InputFileError(f"not valid JSON (truncated?): {err.msg} at line {err.lineno}", path) from None
    if not isinstance(d, dict):
        raise InputFileError(f"not an armcap {what} file (expected a JSON object)", path)
    if kind is not None and d.get("kind") not in (None, kind):
        raise InputFileError(f"not an armcap {what} file (kind is '{d.get('kind')}', expected '{kind}')", path)
    if int(d.get("schema_version", 1) or 1) > 1:
        raise InputFileError(f"written by a newer armcap (schema {d.get('schema_version')}; this one reads 1)", path)
    return d
