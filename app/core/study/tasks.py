"""The default task list the application ships (``app/resources/tasks.json``):
task names (folder names) and their labels, the standard-position take first.

:func:`default_tasks` -> ``("standard", "drinking", "fork", "spoon")``;
:func:`task_labels` -> name -> label.  A broken file is an
:class:`~app.core.errors.InputFileError` naming it.
"""
from __future__ import annotations

import functools
import json
from pathlib import Path

from app.core.errors import InputFileError

TASKS_FILE = Path(__file__).resolve().parents[2] / "resources" / "tasks.json"


@functools.lru_cache(maxsize=4)
def load_tasks(path: Path = TASKS_FILE) -> tuple[dict, ...]:
    """The task entries ({name, label, kind}) of a task-list file."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
        tasks = tuple(d["tasks"])
        if not tasks or not all(isinstance(t, dict) and str(t.get("name", "")).strip() for t in tasks):
            raise ValueError("every task needs a name")
    except FileNotFoundError:
        raise InputFileError("the task list is missing; reinstall armcap", path) from None
    except (ValueError, KeyError, TypeError) as err:
        raise InputFileError(f"not a valid task list ({err}); fix or restore the file", path) from None
    return tasks


def default_tasks(path: Path = TASKS_FILE) -> tuple[str, ...]:
    """Task names of a new project, in order."""
    return tuple(str(t["name"]) for t in load_tasks(path))


@functools.lru_cache(maxsize=4)
def task_labels(path: Path = TASKS_FILE) -> dict[str, str]:
    """name -> label (the name when the file gives none) of the default tasks and of the file's
    ``other_tasks`` (tasks a study may add, such as combing the hair)."""
    try:
        more = json.loads(Path(path).read_text(encoding="utf-8")).get("other_tasks", [])
        more = [t for t in more if isinstance(t, dict) and str(t.get("name", "")).strip()]
    except (OSError, ValueError, AttributeError):
        more = []
    return {str(t["name"]): str(t.get("label") or t["name"]) for t in (*load_tasks(path), *more)}
