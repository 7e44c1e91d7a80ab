"""The dialogs of a new study, which only ask: the new study's folder and tasks, and a trial's
subject, task, number, session and videos (:class:`NewStudyDialog`, :class:`AddTrialDialog`).

Their values are handed to :class:`app.widgets.new_study.StudyTools`, which makes the change.
A video chosen for one camera proposes the others' by its name's camera tag (``cam1.mp4`` →
``cam2.mp4``); the file dialogs open beside the videos (:func:`video_folder`).
"""
from __future__ import annotations

from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QListWidget,
    QListWidgetItem,
    QPushButton,
    QVBoxLayout,
)

from app.workbench.study_view import partner_name

VIDEO_FILTER = "Videos (*.avi *.mp4 *.mov *.mkv *.m4v *.mpg);;All files (*)"


def _default_tasks() -> list[str]:
    try:
        from app.workbench.project import DEFAULT_TASKS
        return list(DEFAULT_TASKS)
    except ImportError:                                    # pragma: no cover - older model
        return ["standard", "drinking", "fork", "spoon"]


# --------------------------------------------------------------------------- dialogs (they only ask)

def _lay_out(dialog, form) -> None:
    """A study dialog's layout: its form, its note and error lines, OK (checked by the dialog's
    ``_check``) and Cancel."""
    ok = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
    ok.accepted.connect(dialog._check)
    ok.rejected.connect(dialog.reject)
    lay = QVBoxLayout(dialog)
    lay.addLayout(form)
    lay.addWidget(dialog.note)
    lay.addWidget(dialog.error)
    lay.addWidget(ok)

class NewStudyDialog(QDialog):
    """The folder of a new study and its task list (the thesis's by default, editable)."""

    def __init__(self, start_folder: str = "", parent=None):
        super().__init__(parent)
        self.setWindowTitle("New study")
        self.folder = QLineEdit()
        self.folder.setPlaceholderText("an empty or new folder for the study (videos stay where they are)")
        browse = QPushButton("Browse…")
        browse.clicked.connect(lambda: self._browse(start_folder))
        self.tasks = QListWidget()
        self.tasks.setObjectName("studyTasks")
        for t in _default_tasks():
            self._add_task_item(t)
        add, remove, reset = QPushButton("Add task"), QPushButton("Remove"), QPushButton("Thesis default")
        add.clicked.connect(lambda: self.tasks.editItem(self._add_task_item("new task")))
        remove.clicked.connect(lambda: [self.tasks.takeItem(self.tasks.row(i)) for i in self.tasks.selectedItems()])
        reset.clicked.connect(self._reset)
        self.note = QLabel("The standard-position take (task 'standard') gives each subject's initial deviation; "
                           "double-click a task to rename it.")
        self.note.setWordWrap(True)
        self.note.setStyleSheet("color: #555;")
        self.error = QLabel()
        self.error.setStyleSheet("color: #b42318;")
        row = QHBoxLayout()
        row.addWidget(self.folder, 1)
        row.addWidget(browse)
        form = QFormLayout()
        form.addRow("folder", row)
        btns = QHBoxLayout()
        for b in (add, remove, reset):
            btns.addWidget(b)
        btns.addStretch(1)
        box = QVBoxLayout()
        box.addWidget(self.tasks)
        box.addLayout(btns)
        form.addRow("tasks", box)
        _lay_out(self, form)
        self.resize(560, 420)

    def _add_task_item(self, name: str) -> QListWidgetItem:
        it = QListWidgetItem(name)
        it.setFlags(it.flags() | Qt.ItemFlag.ItemIsEditable)
        self.tasks.addItem(it)
        return it

    def _reset(self) -> None:
        self.tasks.clear()
        for t in _default_tasks():
            self._add_task_item(t)

    def _browse(self, start: str) -> None:
        d = QFileDialog.getExistingDirectory(self, "Folder of the new study", start)
        if d:
            self.folder.setText(d)

    def values(self) -> tuple[str, list[str]]:
        tasks = [self.tasks.item(k).text().strip() for k in range(self.tasks.count())]
        return self.folder.text().strip(), [t for t in dict.fromkeys(tasks) if t]

    def _check(self) -> None:
        folder, tasks = self.values()
        if not folder:
            self.error.setText("choose the study's folder")
        elif not tasks:
            self.error.setText("a study needs at least one task")
        else:
            self.accept()


def video_folder(project, videos=()) -> str:
    """Where a video file dialog opens: beside a video already chosen, else beside the study's last
    trial's videos, else in the study folder."""
    for v in videos:
        if v and Path(v).parent.is_dir():
            return str(Path(v).parent)
    for t in reversed(list(getattr(project, "trials", []) or [])):
        if t.videos:
            folder = t.videos[0].resolve(project.root).parent
            if folder.is_dir():
                return str(folder)
    return str(project.root) if getattr(project, "root", None) else ""


class AddTrialDialog(QDialog):
    """A trial: its subject, task, number, session and each camera's video.  A video chosen for one
    camera proposes the others' by its name's camera tag (``cam1.mp4`` → ``cam2.mp4``) where that
    file exists and their field is empty; the file dialogs open beside the videos."""

    def __init__(self, project, subject: str | None = None, task: str | None = None, videos=(), note: str = "",
                 n_cameras: int = 2, parent=None):
        super().__init__(parent)
        self.project = project
        self.setWindowTitle("Add a trial")
        self.subject = QComboBox(editable=True)
        self.subject.addItems(list(getattr(project, "subjects", [])))
        self.task = QComboBox(editable=True)
        self.task.addItems(list(getattr(project, "tasks", _default_tasks())))
        self.trial = QLineEdit()
        self.trial.setPlaceholderText("next free number")
        self.standard = QCheckBox("standard-position take (the subject's initial deviation)")
        self.check = QCheckBox("a check of the tracker, not a task (left out of the task tables)")
        self.session = QComboBox(editable=True)
        self.session.setObjectName("session")
        self.session.addItem("")
        sessions = list(getattr(project, "sessions", {}) or {})
        self.session.addItems(sessions)
        self.session.lineEdit().setPlaceholderText("the recording day or set-up, e.g. 2024-05-02 (its calibrations "
                                                   "serve every trial of it)" if not sessions else
                                                   f"a session of the study ({', '.join(sessions[:3])}…) or a new one")
        if sessions:
            self.session.setCurrentText(sessions[-1])
        self.session.setToolTip("the recording session (a day, a set-up) whose calibrations the trial uses; "
                                "empty: none yet")
        self.videos: list[QLineEdit] = []
        form = QFormLayout()
        form.addRow("subject", self.subject)
        form.addRow("task", self.task)
        form.addRow("", self.standard)
        form.addRow("", self.check)
        form.addRow("trial", self.trial)
        form.addRow("session", self.session)
        for c in range(n_cameras):
            e = QLineEdit()
            e.setObjectName(f"video{c + 1}")
            e.setPlaceholderText(f"camera {c + 1}'s video of this trial")
            e.editingFinished.connect(lambda c=c: self.propose_partners(c))
            b = QPushButton("Browse…")
            b.clicked.connect(lambda _=False, e=e: self._browse(e))
            row = QHBoxLayout()
            row.addWidget(e, 1)
            row.addWidget(b)
            form.addRow(f"camera {c + 1} video", row)
            self.videos.append(e)
        swap = QPushButton("Swap cameras")
        swap.clicked.connect(self.swap)
        form.addRow("", swap)
        self.note = QLabel(note)
        self.note.setWordWrap(True)
        self.note.setObjectName("pairingNote")
        self.note.setStyleSheet("color: #9a6700;")
        self.note.setVisible(bool(note))
        self.error = QLabel()
        self.error.setWordWrap(True)
        self.error.setStyleSheet("color: #b42318;")
        _lay_out(self, form)
        if subject:
            self.subject.setCurrentText(subject)
        if task:
            self.task.setCurrentText(task)
        for e, v in zip(self.videos, videos):
            e.setText(str(v))
        self.standard.toggled.connect(lambda on: self.task.setCurrentText("standard") if on else None)
        self.task.currentTextChanged.connect(lambda t: self.standard.setChecked(t == "standard"))
        self.standard.setChecked(self.task.currentText() == "standard")
        self.resize(640, 380)

    def browse_folder(self) -> str:
        """Where the Browse… dialogs open (:func:`video_folder`)."""
        return video_folder(self.project, [e.text().strip() for e in self.videos])

    def _browse(self, edit: QLineEdit) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Video", self.browse_folder(), VIDEO_FILTER)
        if path:
            edit.setText(path)
            self.propose_partners(self.videos.index(edit))

    def propose_partners(self, camera: int) -> list[int]:
        """Fill the empty video fields of the other cameras from camera ``camera``'s file name
        (:func:`~app.workbench.study_view.partner_name`) where that file exists; the cameras filled."""
        src = self.videos[camera].text().strip()
        if not src:
            return []
        filled = []
        for c, e in enumerate(self.videos):
            if c == camera or e.text().strip():
                continue
            name = partner_name(Path(src).name, c)
            if name and name != Path(src).name and (Path(src).parent / name).is_file():
                e.setText(str(Path(src).parent / name))
                filled.append(c)
        if filled:
            self.note.setText("proposed from camera %d's name: %s" % (camera + 1, ", ".join(
                f"camera {c + 1} {Path(self.videos[c].text()).name}" for c in filled)) + " (check, or Swap)")
            self.note.setVisible(True)
        return filled

    def swap(self) -> None:
        a, b = self.videos[0].text(), self.videos[1].text()
        self.videos[0].setText(b)
        self.videos[1].setText(a)

    def values(self) -> dict:
        return {"subject": self.subject.currentText().strip(), "task": self.task.currentText().strip(),
                "videos": [e.text().strip() for e in self.videos], "standard": self.standard.isChecked(),
                "session": self.session.currentText().strip() or None, "trial": self.trial.text().strip() or None,
                "check": self.check.isChecked()}

    def _check(self) -> None:
        v = self.values()
        missing = [f"camera {c + 1}" for c, p in enumerate(v["videos"]) if not p]
        if not v["subject"]:
            self.error.setText("name the subject")
        elif not v["task"]:
            self.error.setText("choose the task")
        elif missing:
            self.error.setText(f"choose the video of {', '.join(missing)}")
        else:
            self.accept()
