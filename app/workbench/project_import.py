"""A folder opened as a :class:`~app.workbench.project.Project`: a study (its record,
``study.json``), an older study folder (an ``armcap_project.json``, or the demo's schema-1
``study.json``: migrated to the record on open, the old file kept beside it) or a processed trial
folder (trial.json; not saved until the operator saves it)."""
from __future__ import annotations

import json
import shutil
from pathlib import Path

from app.core.formats import study_file as sf
from app.core.formats.trial_folder import recover_trial
from app.workbench.project import (
    DEFAULT_TASKS,
    TRIAL_FILE,
    Project,
    TrialEntry,
    normal_ratios,
    video_ref,
)
from app.workbench.project_errors import NewerSchemaError, ProjectError


def _read_json(path: Path, what: str) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:       # a binary file: one line, not a traceback
        raise ProjectError(f"{path}: not an armcap {what} (not UTF-8 text at byte {err.start})") from None
    except OSError as err:
        raise ProjectError(f"{path}: cannot read the {what} ({err.strerror})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise ProjectError(f"{path}: the {what} is damaged (truncated?): {err.msg} at line {err.lineno}") from None
    if not isinstance(d, dict):
        raise ProjectError(f"{path}: not an armcap {what}")
    if int(d.get("schema_version", 1) or 1) > 1:
        raise NewerSchemaError(f"{path}: written by a newer armcap (schema {d.get('schema_version')})")
    return d


def _raw_takes(root: Path, raw: Path | None = None) -> dict[str, tuple[Path, dict]]:
    """Raw takes by id: (the take's folder, its take.json facts), from raw/demo.json or take.json files."""
    out: dict[str, tuple[Path, dict]] = {}
    raw = raw if raw is not None and raw.is_dir() else root / "raw"
    man = raw / "demo.json"
    if man.is_file():
        try:
            d = json.loads(man.read_text(encoding="utf-8"))
            for e in d.get("takes", []):
                out[str(e["id"])] = (raw / e.get("path", e["id"]), {**e, "_relative_to": str(raw)})
        except (OSError, ValueError, KeyError, TypeError):
            pass
    if raw.is_dir():
        for tj in raw.glob("*/*/*/take.json"):
            tid = "/".join(tj.parent.relative_to(raw).parts)
            if tid not in out:
                try:
                    out[tid] = (tj.parent, {**json.loads(tj.read_text(encoding="utf-8")),
                                            "_relative_to": str(tj.parent)})
                except (OSError, ValueError):
                    pass
    return out


def entry_from_trial_folder(project: Project, folder: Path, tid: str | None = None, videos=(),
                            take: tuple[Path, dict] | None = None, standard=None, seeds=None,
                            check: bool | None = None) -> TrialEntry:
    """A trial entry from a processed trial folder (trial.json) and, when known,
    its raw take (seeds, offsets); paths made relative to the project."""
    folder = Path(folder)
    recover_trial(folder)                      # a write a crash interrupted between its two renames
    meta = _read_json(folder / TRIAL_FILE, "trial file") if (folder / TRIAL_FILE).is_file() else {}
    try:
        ratios = normal_ratios(meta.get("ratios"))
    except (TypeError, ValueError) as err:
        raise ProjectError(f"{folder}: trial.json 'ratios' {meta.get('ratios')!r}: {err}") from None
    tk = take[1] if take else {}
    subj = str(meta.get("subject") or tk.get("subject") or "")
    task = str(meta.get("task") or tk.get("task") or "")
    trial = str(meta.get("trial") or tk.get("trial") or "")
    tid = tid or f"{subj}/{task}/{trial}"
    base = project.root or folder

    def find(rel, *anchors):
        if not rel:
            return None
        p = Path(rel)
        if p.is_absolute():
            return p
        for a in anchors:
            if a is not None and (Path(a) / p).exists():
                return Path(a) / p
        return Path(anchors[0]) / p if anchors and anchors[0] is not None else p
    raw_anchor = Path(tk["_relative_to"]) if tk.get("_relative_to") else None
    vids = list(videos) or list(meta.get("videos") or []) or [str(v) for v in tk.get("videos", [])]
    vpaths = [find(v, base, raw_anchor, folder) for v in vids]
    cals = [find(c, folder) for c in (meta.get("calibrations") or [])]
    if not cals:
        for k in range(1, len(vpaths) + 1):
            for cand in (base / "calibration" / f"camera{k}.json", base / "raw" / "calibration" / f"camera{k}.json"):
                if cand.is_file():
                    cals.append(cand)
                    break
    if seeds is not None:
        seeds = find(seeds, base)
    elif tk.get("seeds"):
        seeds = find(tk.get("seeds"), raw_anchor, base)
    offsets = meta.get("offsets")
    if offsets is None and "offset" in tk:
        offsets = [0, int(tk["offset"])]
    if offsets is None and isinstance(tk.get("offsets"), list):
        offsets = tk["offsets"]
    entry = TrialEntry(
        id=tid, subject=subj or tid.split("/")[0], task=task, trial=trial,
        videos=[video_ref(project, p) for p in vpaths],
        calibrations=[project.store_path(c) for c in cals],
        seeds=project.store_path(seeds) if seeds is not None else None,
        results=project.store_path(folder) if (folder / TRIAL_FILE).is_file() else None,
        offsets=[int(o) for o in (offsets or [0] * max(2, len(vpaths)))],
        every=int(meta.get("every") or tk.get("every") or 1),
        m_ratio=float(meta.get("m_ratio") or tk.get("m_ratio") or 1.0 / 3.0),
        ruler_mm=meta.get("ruler_mm") or tk.get("ruler_mm"),
        detect_settings=meta.get("detect_settings"),
        standard=standard if standard is not None else tk.get("standard"),
        sync_frame=_sync_frame(tk, meta),
        marks={"start": meta.get("start_frame", tk.get("start_frame")),
               "end": meta.get("end_frame", tk.get("end_frame"))},
        recorded=meta.get("recorded") or tk.get("recorded") or None,
        ratios=ratios,
        session=meta.get("session") or tk.get("session") or None,
        check=bool(check if check is not None else (meta.get("check") or tk.get("check"))),
        offset_mode=_offset_mode(folder),
        start_frame=_first(meta.get("process_start_frame")),    # as processed (the demo's); else the sync frame
        end_frame=_first(meta.get("process_end_frame")),
    )
    project.refresh_state(entry)
    return entry


def _first(*values) -> int | None:
    return next((int(v) for v in values if v is not None), None)


def _offset_mode(folder: Path) -> str:
    """How a processed trial's offset was set (its sync.json ``method``); ``auto`` when not processed."""
    try:
        m = json.loads((folder / "sync.json").read_text(encoding="utf-8")).get("method")
    except (OSError, ValueError, AttributeError):
        return "auto"
    return m if m in ("auto", "manual") else "auto"


def _sync_frame(take: dict, meta: dict) -> int | None:
    """The sync event's camera-1 frame: the raw take's event, else the first processed frame
    (processing starts at the seeds, given at the sync frame)."""
    ev = (take.get("events") or {}).get("sync")
    if ev is not None:
        return int(ev)
    frames = meta.get("frames")
    return int(frames[0]) if isinstance(frames, list) and frames else None


def project_from_study(folder) -> Project:
    """A project over a study folder (study.json, results/, raw/); not saved yet."""
    root = Path(folder).absolute()
    sj = root / sf.STUDY_FILE
    d = _read_json(sj, "study file")
    if d.get("kind") not in (None, "armcap.study"):
        raise ProjectError(f"{sj}: not an armcap study (kind '{d.get('kind')}')")
    entries = d.get("trials")
    if not isinstance(entries, list):
        raise ProjectError(f"{sj}: no 'trials' list")
    tasks = [str(t) for t in d.get("tasks") or DEFAULT_TASKS]
    project = Project(name=str(d.get("name") or root.name), root=root, source=sf.STUDY_FILE, tasks=tasks)
    takes = _raw_takes(root, project.path(d["raw"]) if d.get("raw") else None)
    for k, e in enumerate(entries, start=1):
        if not isinstance(e, dict) or "path" not in e:
            raise ProjectError(f"{sj}: trial entry {k} has no 'path'")
        tf = project.path(e["path"])
        tid = str(e.get("id") or f"{e.get('subject')}/{e.get('task')}/{e.get('trial')}")
        project.add_trial(entry_from_trial_folder(project, tf, tid, e.get("video_paths") or (),
                                                  takes.get(tid), e.get("standard"), e.get("seeds"),
                                                  e.get("check")))
    checks = {t.task for t in project.check_trials()} - {t.task for t in project.task_trials()}
    project.tasks = [t for t in project.tasks if t not in checks]      # a check's name is not a task
    return project


def open_project(folder) -> Project:
    """A study folder (or its record), an older study folder (migrated: see :func:`migrate`) or a
    processed trial folder."""
    p = Path(folder)
    if p.is_file():
        p = p.parent if p.name in (sf.STUDY_FILE, sf.OLD_PROJECT_FILE, TRIAL_FILE) else p
    if not p.exists():
        recover_trial(p)                    # a trial folder a kill left between the two renames of its swap
    if not p.exists():
        raise ProjectError(f"{p}: no such folder")
    found = sf.find_study(p)
    if found is not None and found[0] == "record":
        return Project.load(p)
    if found is not None and found[0] == "old-study" and _lists_for(found[1]) == sf.OLD_PROJECT_FILE:
        raise ProjectError(f"{p}: the study's record {sf.OLD_PROJECT_FILE} is missing (deleted or moved); "
                           f"{sf.STUDY_FILE} beside it lists only the trials processed so far: put "
                           f"{sf.OLD_PROJECT_FILE} back (or its backup {sf.OLD_PROJECT_FILE}.bak1); nothing was changed")
    if found is not None:
        project = Project.load(found[1]) if found[0] == "old-project" else project_from_study(p)
        migrate(project)
        return project
    if (p / TRIAL_FILE).exists():
        project = Project(name=p.name, root=p.absolute(), source=TRIAL_FILE)
        project.add_trial(entry_from_trial_folder(project, p.absolute()))
        return project
    raise ProjectError(f"{p}: {sf.missing_study_line(p, trial_too=True)}")


def _lists_for(path: Path) -> str | None:
    """The manifest a schema-1 study list was written for (``"project"``), None for the demo's own."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d.get("project") if isinstance(d, dict) else None


def migrate(project: Project) -> list[Path]:
    """Write an older folder's study as this armcap's record (``study.json``), the old file kept
    under :func:`app.core.formats.study_file.backup_name` (``armcap_project.schema2-backup.json``,
    ``study.schema1-backup.json``); returns the backups.  A folder that cannot be written stays
    as it was (the project opens; saving says why)."""
    backups: list[Path] = []
    try:
        with sf.study_lock(project.root):
            sj = project.root / sf.STUDY_FILE
            if sj.is_file() and sf.find_study(project.root) != ("record", sj):
                dst = sf.backup_name(sj)
                shutil.copy2(sj, dst)               # the schema-1 study list, before the record replaces it
                backups.append(dst)
            project.save()
            backups += sf.keep_old_files(project.root)
    except (OSError, ProjectError, sf.StudyFileError):
        return backups
    return backups
