"""The study model's record: read from ``<folder>/study.json``, and saved into it without losing
what another command wrote meanwhile.

A mixin of :class:`app.workbench.project.Project` (kept apart from the model: one idea); it uses the
model's ``root``, ``loaded``, ``last_merge``, ``trials``, ``sessions``, ``tasks``, ``subjects``,
``settings``, ``extra``, ``to_dict``, ``from_dict``, ``path`` and ``refresh_state``.

Saving never loses work: the record is written atomically under the study's lock, the previous one
kept as ``study.json.bak1`` (… ``.bak3``), a record written by a newer armcap is refused and never
overwritten.  A model read from the record saves only its own changes (:meth:`RecordMixin.changes`,
measured against the record as it was read or last written, ``loaded``) into the record as it is
then (:func:`app.core.formats.study_merge.merge`; a value changed both ways: this model's).
"""
from __future__ import annotations

import os
from dataclasses import fields
from pathlib import Path

from app import __version__
from app.core.formats import study_file as sf
from app.core.formats import study_merge as sm
from app.workbench.project_errors import NewerSchemaError, ProjectError


class RecordMixin:
    """Reading and saving the study record (see the module docstring)."""

    def changes(self) -> list[sm.Change]:
        """This model's own changes since it read or last wrote the record (everything, for a model
        never read or written)."""
        return sm.changes(self.loaded or {}, self.to_dict())

    def save(self, folder=None) -> Path:
        """Write the study record (atomically, under the study's lock, with a backup); ``folder`` = Save As.

        Into its own folder, a model that was read from (or written to) the record writes only its own
        changes (:meth:`changes`) into the record as it is now: under the lock the record is read
        again, the changes applied (:func:`app.core.formats.study_merge.merge`; a value changed here
        and elsewhere: this model's), the result written, and this model becomes the merged record
        (its entries updated in place, the trials added elsewhere joining it; ``last_merge`` says what
        came from elsewhere).  A Save As, a model never read, or a folder without a readable record of
        this schema is written whole."""
        new_root = Path(folder).absolute() if folder is not None else self.root
        if new_root is None:
            raise ProjectError("the project has no folder yet: choose one (Save As)")
        same = self.root is not None and Path(new_root) == Path(self.root).absolute()
        if self.root is not None and not same:
            self._rebase(Path(new_root))
        self.root = Path(new_root)
        software = f"armcap {__version__}"
        try:
            with sf.study_lock(self.root):
                now = self._record_now() if same and self.loaded is not None else None
                self.last_merge = None
                if now is None:
                    path = sf.write_record(self.root, self.to_dict(), software)
                else:
                    record, merge = sm.merge(self.loaded, self.to_dict(), now)
                    merged = type(self).from_dict(record, root=self.root)
                    for t in merged.trials:
                        merged.refresh_state(t)
                    path = sf.write_record(self.root, merged.to_dict(), software)
                    self._adopt(merged)
                    self.last_merge = merge
        except sf.NewerStudyError as err:
            raise NewerSchemaError(str(err)) from None
        except sf.StudyFileError as err:
            raise ProjectError(str(err)) from None
        self.loaded = self.to_dict()
        return path

    def _record_now(self) -> dict | None:
        """The folder's record as it is now, as this model writes it (None: no record of this schema
        there, or one that cannot be read: it is written whole, the old file kept as ``.bak1``; one of
        a newer armcap: :func:`~app.core.formats.study_file.write_record` refuses it, never overwritten)."""
        found = sf.find_study(self.root)
        if found is None or found[0] != "record":
            return None
        try:
            return type(self).from_dict(sf.read_record(found[1]), root=self.root, where=str(found[1])).to_dict()
        except (sf.StudyFileError, ProjectError):
            return None

    def _adopt(self, other) -> None:
        """Become ``other`` (the merged record) in place: the entries both hold are updated (objects kept,
        so views holding them follow), the others taken or dropped as ``other`` has them."""
        mine = {t.id: t for t in self.trials}
        trials = []
        for t in other.trials:
            e = mine.get(t.id)
            if e is not None:
                for f in fields(e):
                    setattr(e, f.name, getattr(t, f.name))
                t = e
            trials.append(t)
        self.trials[:] = trials
        sessions = {}
        for name, s in other.sessions.items():
            e = self.sessions.get(name)
            if e is not None:
                for f in fields(e):
                    setattr(e, f.name, getattr(s, f.name))
                s = e
            sessions[name] = s
        self.sessions.clear()
        self.sessions.update(sessions)
        self.tasks[:] = other.tasks
        self.subjects[:] = other.subjects
        self.settings.clear()
        self.settings.update(other.settings)
        self.extra.clear()
        self.extra.update(other.extra)
        self.name, self.source, self.control_points = other.name, other.source, other.control_points

    def _rebase(self, new_root: Path) -> None:
        """Stored relative paths made relative to ``new_root`` (Save As)."""
        old = self

        def move(rel):
            if rel is None:
                return None
            p = old.path(rel).absolute()
            try:
                return Path(os.path.relpath(p, new_root)).as_posix()
            except ValueError:         # another drive
                return str(p)
        for t in self.trials:
            for v in t.videos:
                v.path = move(v.path)
            t.calibrations = [move(c) for c in t.calibrations]
            t.seeds, t.results = move(t.seeds), move(t.results)
        for s in self.sessions.values():
            s.calibrations = [move(c) for c in s.calibrations]
            s.sources = [move(c) for c in s.sources]
        self.control_points = move(self.control_points)

    @classmethod
    def load(cls, folder):
        """Read ``folder/study.json`` (or that file itself, or an old ``armcap_project.json``)."""
        p = Path(folder)
        if p.suffix == ".json":
            path = p
        else:
            found = sf.find_study(p)
            if found is None:
                raise ProjectError(f"{p}: {sf.missing_study_line(p)}")
            if found[0] == "old-study":
                raise ProjectError(f"{found[1]}: a study list of an older armcap (schema 1): open the folder "
                                   "(it is migrated to this armcap's study record)")
            path = found[1]
        try:
            d = sf.read_record(path)
        except sf.NewerStudyError as err:
            raise NewerSchemaError(str(err)) from None
        except sf.StudyFileError as err:
            raise ProjectError(str(err)) from None
        project = cls.from_dict(d, root=path.parent.absolute(), where=str(path))
        project.loaded = project.to_dict()
        return project
