"""The study results view: the report's tables on screen (thesis Tables 2.1,
4.1–4.3, 4.5–4.9 and Appendix C), flagged cells coloured and marked.

Nothing here computes a range, a mean or an SD: :func:`study_results` reads
the processed trials and asks :mod:`app.core.report` for its tables — the
very :class:`~app.core.report.tables.ReportTable` objects the PDF / HTML
report draws — and :class:`QtResultsView` shows their display cells
(``ReportTable.cell``: clinical values, ``*`` after a value beyond the
normal range of motion).  :func:`study_results` has no Qt in it and runs
on a worker thread (``progress(done, total)``, ``should_stop()``).

Layout: a switch raw (Table 4.1) / initial deviation taken into account
(Table 4.2) that every range table follows; tabs Tasks (4.1/4.2, 4.3,
4.9), Subjects (Appendix C), Trials (one trial's range and arc, data
quality), Error analysis (4.5–4.8), Calibration and sync; the normal range
of motion (Table 2.1) beside them where the view is wide enough for both the
widest study table and it, else in a tab of its own; the angle convention named
above.  Nothing in the view sets a least width beyond its controls': a table
wider than the page scrolls sideways, so the window can be as narrow as a
netbook's.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QAction, QBrush, QColor, QFont, QGuiApplication, QKeySequence
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QFrame,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QScrollArea,
    QSizePolicy,
    QSplitter,
    QTableView,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from app.core.report import tables as T
from app.core.report.report_table import FLAG_NOTE, ReportTable
from app.core.report.tables_ranges import normal_rom_table, trial_range_table

log = logging.getLogger(__name__)

FLAG_ROLE = int(Qt.ItemDataRole.UserRole) + 1      # data(index, FLAG_ROLE) -> bool: beyond normal ROM
WRAP_CHARS = 18                                     # a cell longer than this shows "a / b" on two lines
FLAG_COLOR = "#b03a2e"                              # as the PDF / HTML report
FLAG_BACKGROUND = "#fdecea"
ANGLE_CHOICES = ("raw angles — Table 4.1", "initial deviation taken into account — Table 4.2")
ANGLES_LEAST_CHARS = 18                             # the angles switch narrows to this many characters
TAB_TITLES = ("Tasks (4.1–4.3, 4.9)", "Subjects (Appendix C)", "Trials", "Error analysis (4.5–4.8)",
              "Calibration, sync, settings")


# --------------------------------------------------------------------------
# the data (no Qt): the core's report tables, grouped for the view
# --------------------------------------------------------------------------
@dataclass
class StudyResults:
    """The tables of one study, as :mod:`app.core.report` builds them.

    Range tables come in pairs keyed by ``corrected`` (False = raw, True =
    initial deviation subtracted; True is absent without standard takes)."""
    name: str
    path: Path | None
    n_task_trials: int
    convention: str
    task_ranges: dict = field(default_factory=dict)       # bool -> Table 4.1 / 4.2
    required: dict = field(default_factory=dict)          # bool -> Table 4.9
    performance: ReportTable | None = None              # Table 4.3
    subjects: dict = field(default_factory=dict)          # bool -> [Appendix C table per subject]
    trials: dict = field(default_factory=dict)            # trial id -> {bool: range table}
    trial_extra: dict = field(default_factory=dict)       # trial id -> [5–6 ruler table, data quality]
    errors: list = field(default_factory=list)            # Tables 4.5–4.8 the study supports
    other: list = field(default_factory=list)             # calibration, sync, settings
    normal: ReportTable = field(default_factory=normal_rom_table)
    texts: list = field(default_factory=list)             # the report's remarks ("no standard takes: …")
    problems: list = field(default_factory=list)          # trials left out, and why

    @property
    def has_corrected(self) -> bool:
        return True in self.task_ranges

    def all_tables(self) -> list[ReportTable]:
        out = list(self.task_ranges.values()) + list(self.required.values())
        out += [self.performance] if self.performance is not None else []
        for ts in self.subjects.values():
            out += ts
        for d in self.trials.values():
            out += list(d.values())
        for ts in self.trial_extra.values():
            out += ts
        return out + self.errors + self.other + [self.normal]


def study_results(study, progress=None, should_stop=None, note=None) -> StudyResults | None:
    """Read the processed trials of ``study`` (:class:`~app.core.formats.trial_folder.StudyData`)
    and collect the report's tables; None when ``should_stop()`` turned true.

    A trial without results (no trial.json yet) or whose files cannot be
    read is left out and listed in ``problems``; the others still count."""
    from app.core.errors import ArmcapError
    from app.core.formats.trial_folder import TRIAL_FILE, StudyData, read_trial
    from app.core.report.study_report import build_study_report
    stop = should_stop or (lambda: False)
    tick = progress or (lambda d, t: None)
    say = note or (lambda s: None)
    refs = list(study.trials)
    total = len(refs) + 1
    trials, problems = {}, []
    for k, ref in enumerate(refs):
        if stop():
            return None
        say(f"reading {ref.id}")
        if not (Path(ref.path) / TRIAL_FILE).is_file():
            problems.append(f"{ref.id}: not processed yet")
        else:
            try:
                trials[ref.id] = read_trial(ref.path)
            except ArmcapError as err:
                log.warning("results view: %s left out: %s", ref.id, err)
                problems.append(f"{ref.id}: {err}")
        tick(k + 1, total)
    if stop():
        return None
    say("building the tables")
    kept = StudyData(study.path, study.meta, [r for r in refs if r.id in trials])
    res = StudyResults(name=study.name, path=study.path, n_task_trials=len(kept.task_trials()), convention="",
                       problems=problems)
    if res.n_task_trials:
        rep = build_study_report(kept, trials, angles="both", examples=False)
        _sort_tables(res, rep)
    for tid, t in trials.items():
        ts = T.summarise(t)
        res.trials[tid] = {False: trial_range_table(ts, False, t.angles.description)}
        if ts.ranges_corrected is not None:
            res.trials[tid][True] = trial_range_table(ts, True, t.angles_corrected.description)
        res.trial_extra[tid] = [x for x in (T.ruler_trial_table(ts, t.ruler_mm), T.quality_table(t))
                                if x is not None]
    if not res.convention and trials:
        res.convention = next(iter(trials.values())).angles.description
    tick(total, total)
    return res


def _sort_tables(res: StudyResults, rep) -> None:
    """The study report's tables into the view's groups, by their keys."""
    res.texts = [b.text for b in rep.blocks if b.kind == "text"]
    for t in rep.tables:
        k = t.key
        corrected = k.endswith("_corrected")
        if k.startswith(("table_4_1_", "table_4_2_")):
            res.task_ranges[corrected] = t
            res.convention = res.convention or (t.convention or "")
        elif k.startswith("table_4_9_"):
            res.required[corrected] = t
        elif k.startswith("table_4_3_"):
            res.performance = t
        elif k.startswith("appendix_c_"):
            res.subjects.setdefault(corrected, []).append(t)
        elif k.startswith(("table_4_5", "table_4_6", "table_4_7", "table_4_8")):
            res.errors.append(t)
        elif k.startswith("table_2_1"):
            res.normal = t
        elif t.in_document:
            res.other.append(t)


# --------------------------------------------------------------------------
# one table on screen
# --------------------------------------------------------------------------
class ReportTableModel(QAbstractTableModel):
    """A :class:`ReportTable` read-only: the display text is ``table.cell(r, c)``;
    a flagged cell is red, bold, tinted, its tooltip says why, FLAG_ROLE True."""

    def __init__(self, table: ReportTable, parent=None):
        super().__init__(parent)
        self.table = table
        self._align = table.align
        self._bold = QFont()
        self._bold.setBold(True)

    def rowCount(self, parent=QModelIndex()) -> int:  # noqa: N802 - Qt name
        return 0 if parent.isValid() else len(self.table.rows)

    def columnCount(self, parent=QModelIndex()) -> int:  # noqa: N802
        return 0 if parent.isValid() else len(self.table.columns)

    def flagged(self, r: int, c: int) -> bool:
        return (r, c) in self.table.flags

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid():
            return None
        r, c = index.row(), index.column()
        if role == Qt.ItemDataRole.DisplayRole:       # long "a / b" meanings on two lines: narrower tables
            text = self.table.cell(r, c)
            return text.replace(" / ", " /\n", 1) if len(text) > WRAP_CHARS and " / " in text else text
        if role == FLAG_ROLE:
            return self.flagged(r, c)
        if role == Qt.ItemDataRole.TextAlignmentRole:
            h = Qt.AlignmentFlag.AlignRight if self._align[c] == "r" else Qt.AlignmentFlag.AlignLeft
            return int(h | Qt.AlignmentFlag.AlignVCenter)
        if self.flagged(r, c):
            if role == Qt.ItemDataRole.ForegroundRole:
                return QBrush(QColor(FLAG_COLOR))
            if role == Qt.ItemDataRole.BackgroundRole:
                return QBrush(QColor(FLAG_BACKGROUND))
            if role == Qt.ItemDataRole.FontRole:
                return self._bold
            if role == Qt.ItemDataRole.ToolTipRole:
                return FLAG_NOTE.replace("* = ", "")
        return None

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):  # noqa: N802
        if role == Qt.ItemDataRole.DisplayRole and orientation == Qt.Orientation.Horizontal:
            return self.table.columns[section]
        return None


def table_notes(t: ReportTable, convention: bool = True) -> list[str]:
    """The lines the report prints under a table (notes, the flag legend, the convention unless
    ``convention`` is False: the results view says it once, in its heading)."""
    notes = list(t.notes) + ([FLAG_NOTE] if t.flags else [])
    if t.convention and convention:
        notes.append(f"Convention — {t.convention}")
    return notes


class QtReportTable(QWidget):
    """Title, the table (sized to its rows; the page scrolls, not the table) and its notes.
    Ctrl+C copies the selected cells as tab-separated text."""

    def __init__(self, table: ReportTable, parent=None, convention: bool = True):
        super().__init__(parent)
        self.table = table
        self.setObjectName(f"table_{table.key}")
        self.title = _rich(f"<b>{_esc(table.title)}</b>" + (f" <span style='color:#666'>({_esc(table.units)})"
                                                               "</span>" if table.units else ""))
        self.model = ReportTableModel(table, self)
        self.view = QTableView(self)
        self.view.setModel(self.model)
        self.view.verticalHeader().hide()
        self.view.setSelectionMode(QAbstractItemView.SelectionMode.ExtendedSelection)
        self.view.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.view.setAlternatingRowColors(True)
        self.view.setVerticalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.view.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.view.horizontalHeader().setDefaultAlignment(Qt.AlignmentFlag.AlignBottom | Qt.AlignmentFlag.AlignHCenter)
        self.view.setSizePolicy(QSizePolicy.Policy.Fixed, QSizePolicy.Policy.Fixed)
        copy = QAction("Copy", self.view)
        copy.setShortcut(QKeySequence.StandardKey.Copy)
        copy.setShortcutContext(Qt.ShortcutContext.WidgetShortcut)
        copy.triggered.connect(self.copy_selection)
        self.view.addAction(copy)
        self.notes = _rich("<br>".join(_esc(n) for n in table_notes(table, convention)))
        self.notes.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
        self.notes.setStyleSheet("color:#555; font-size:8pt")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 4, 0, 8)
        lay.setSpacing(2)
        lay.addWidget(self.title)
        lay.addWidget(self.view)
        lay.addWidget(self.notes)
        self._fit()

    def _fit(self) -> None:
        """The table as large as its cells: no scroll bars of its own (the page scrolls)."""
        v = self.view
        v.resizeColumnsToContents()
        v.resizeRowsToContents()
        hh = v.horizontalHeader()
        h = hh.sizeHint().height() + 2 * v.frameWidth()
        h += sum(v.rowHeight(r) for r in range(self.model.rowCount()))
        v.setFixedSize(hh.length() + 2 * v.frameWidth() + 2, h + 2)

    def text(self, r: int, c: int) -> str:
        """The cell's text as the report prints it (the view may wrap it on two lines)."""
        return self.table.cell(r, c)

    def copy_selection(self) -> str:
        idx = sorted(self.view.selectionModel().selectedIndexes(), key=lambda i: (i.row(), i.column()))
        if not idx:
            return ""
        rows: dict = {}
        for i in idx:
            rows.setdefault(i.row(), {})[i.column()] = self.text(i.row(), i.column())
        cols = sorted({i.column() for i in idx})
        txt = "\n".join("\t".join(r.get(c, "") for c in cols) for _, r in sorted(rows.items()))
        QGuiApplication.clipboard().setText(txt)
        return txt


def _esc(s: str) -> str:
    return str(s).replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _n(k: int, what: str) -> str:
    return f"{k} {what}{'' if k == 1 else 's'}"


def _rich(html: str) -> QLabel:
    """A word-wrapped label of (escaped) rich text."""
    lab = QLabel(html)
    lab.setTextFormat(Qt.TextFormat.RichText)
    lab.setWordWrap(True)
    return lab


class _Page(QScrollArea):
    """A scrolling column of tables (and remarks)."""

    def __init__(self, parent=None, convention: bool = False):
        super().__init__(parent)
        self.setWidgetResizable(True)
        self.setFrameShape(QFrame.Shape.NoFrame)
        self.convention = convention          # each table repeats the convention (else: the heading says it once)
        self.tables: list[QtReportTable] = []
        self.set_content([])

    def set_content(self, items) -> None:
        """``items``: ReportTables and strings (remarks), top to bottom."""
        box = QWidget()
        lay = QVBoxLayout(box)
        lay.setContentsMargins(6, 4, 6, 4)
        self.tables = []
        for it in items:
            if it is None:
                continue
            if isinstance(it, str):
                lay.addWidget(_rich(_esc(it)))
            else:
                w = QtReportTable(it, box, convention=self.convention)
                self.tables.append(w)
                lay.addWidget(w)
        lay.addStretch(1)
        old = self.takeWidget()
        if old is not None:
            old.deleteLater()
        self.setWidget(box)


# --------------------------------------------------------------------------
# the view
# --------------------------------------------------------------------------
class QtResultsView(QWidget):
    """The study's tables; :meth:`set_results` with a :class:`StudyResults`.

    Signals: ``refreshRequested()`` (the Refresh button), ``correctedChanged(bool)``.
    """

    refreshRequested = Signal()
    correctedChanged = Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setObjectName("resultsView")
        self.results: StudyResults | None = None
        self.corrected = False
        self.heading = _rich("No study results yet.")
        self.heading.setObjectName("resultsHeading")
        self.angles = QComboBox()
        self.angles.setObjectName("resultsAngles")
        self.angles.addItems(list(ANGLE_CHOICES))
        self.angles.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.angles.setMinimumContentsLength(ANGLES_LEAST_CHARS)   # narrower than its longest choice: elided
        self.angles.setToolTip("range tables without (Table 4.1) or with (Table 4.2) each subject's initial "
                               "deviation (standard-position take) subtracted")
        self.angles.currentIndexChanged.connect(lambda i: self.set_corrected(i == 1))
        self.refresh = QPushButton("Refresh")
        self.refresh.setToolTip("read the processed trials again")
        self.refresh.clicked.connect(self.refreshRequested)
        self.status = QLabel("")
        self.status.setObjectName("resultsStatus")
        self.status.setStyleSheet("color:#555")
        bar = QHBoxLayout()
        bar.addWidget(QLabel("angles:"))
        bar.addWidget(self.angles)
        bar.addWidget(self.refresh)
        bar.addWidget(self.status, 1)

        self.tabs = QTabWidget()
        self.pages = [_Page() for _ in TAB_TITLES]
        self.tasks_page, self.subjects_page, self.trials_page, self.errors_page, self.other_page = self.pages
        trials_tab = QWidget()
        tl = QVBoxLayout(trials_tab)
        tl.setContentsMargins(0, 0, 0, 0)
        self.trial_choice = QComboBox()
        self.trial_choice.setObjectName("resultsTrial")
        self.trial_choice.currentIndexChanged.connect(lambda _i: self._fill_trial())
        row = QHBoxLayout()
        row.addWidget(QLabel(" trial:"))
        row.addWidget(self.trial_choice, 1)
        tl.addLayout(row)
        tl.addWidget(self.trials_page, 1)
        for title, page in zip(TAB_TITLES, self.pages):
            self.tabs.addTab(trials_tab if page is self.trials_page else page, title)
        self.normal_page = _Page()
        self.normal_page.set_content([normal_rom_table()])
        side = QWidget()
        sl = QVBoxLayout(side)
        sl.setContentsMargins(0, 0, 0, 0)
        sl.addWidget(QLabel("<b>Reference</b>"))
        sl.addWidget(self.normal_page, 1)
        self.side = side
        split = QSplitter(Qt.Orientation.Horizontal)
        split.addWidget(self.tabs)
        split.addWidget(side)
        split.setStretchFactor(0, 3)
        split.setStretchFactor(1, 1)
        ref = self.normal_page.tables[0] if self.normal_page.tables else None
        self.ref_width = (ref.view.width() + 40) if ref is not None else 520
        split.setSizes([960, self.ref_width])            # the study tables first, beside the reference
        self.splitter = split
        # too narrow for the widest study table and the reference side by side: the reference
        # becomes a tab of its own (Table 4.1 was cut at "oc…")
        self.ref_tab_page = _Page()
        self.ref_tab_page.set_content([normal_rom_table()])
        self.reference_beside = True
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 4, 4, 4)
        lay.addWidget(self.heading)
        lay.addLayout(bar)
        lay.addWidget(split, 1)
        self._update_switch()

    # -- state ------------------------------------------------------------------
    def set_results(self, res: StudyResults | None) -> None:
        self.results = res
        self.trial_choice.blockSignals(True)
        keep = self.trial_choice.currentText()
        self.trial_choice.clear()
        if res is not None:
            self.trial_choice.addItems(list(res.trials))
            if keep in res.trials:
                self.trial_choice.setCurrentText(keep)
        self.trial_choice.blockSignals(False)
        if res is not None and not res.has_corrected and self.corrected:
            self.corrected = False
        self._update_switch()
        self._fill()

    def set_corrected(self, on: bool) -> None:
        """Show the range tables with the initial deviation subtracted (Table 4.2 layout) or raw (4.1)."""
        on = bool(on) and (self.results is None or self.results.has_corrected)
        changed = on != self.corrected
        self.corrected = on
        self._update_switch()
        if changed:
            self._fill()
            self.correctedChanged.emit(on)

    def set_current_trial(self, trial_id: str | None) -> None:
        if trial_id and self.results is not None and trial_id in self.results.trials:
            self.trial_choice.setCurrentText(trial_id)

    def set_status(self, text: str) -> None:
        self.status.setText(text)

    def _update_switch(self) -> None:
        self.angles.blockSignals(True)
        self.angles.setCurrentIndex(1 if self.corrected else 0)
        self.angles.blockSignals(False)
        ok = self.results is not None and self.results.has_corrected
        self.angles.setEnabled(ok)
        if self.results is not None and not ok:
            self.angles.setToolTip("no initial deviation: the task takes have no standard-position take")

    # -- filling ------------------------------------------------------------------
    def _fill(self) -> None:
        res, c = self.results, self.corrected
        if res is None:
            self.heading.setText("No study results yet.")
            for p in self.pages:
                p.set_content([])
            return
        subj = len({t.split("/")[0] for t in res.trials})
        self.heading.setText(
            f"<b>{_esc(res.name)}</b> — {_n(res.n_task_trials, 'task take')}, {_n(subj, 'subject')}; "
            f"{'initial deviation taken into account (Table 4.2)' if c else 'raw angles (Table 4.1)'}<br>"
            f"<span style='color:#444'>Convention — {_esc(res.convention or 'unknown')}</span>")
        extra = [f"Left out: {p}" for p in res.problems]
        if not res.n_task_trials:
            extra.insert(0, "No processed task takes: the study tables need at least one.")
        self.tasks_page.set_content(extra + [res.task_ranges.get(c), res.performance, res.required.get(c)])
        self.subjects_page.set_content(list(res.subjects.get(c, [])))
        self.errors_page.set_content(res.errors + [s for s in res.texts if "Table" in s])
        self.other_page.set_content(res.other)
        self._fill_trial()

    def _fill_trial(self) -> None:
        res = self.results
        tid = self.trial_choice.currentText()
        if res is None or tid not in res.trials:
            self.trials_page.set_content([])
            return
        d = res.trials[tid]
        items = [d.get(self.corrected, d[False])]
        if self.corrected and True not in d:
            items.insert(0, "This trial has no initial deviation (no standard-position take): raw values.")
        self.trials_page.set_content(items + res.trial_extra.get(tid, []))
        self._place_reference()

    # -- the reference beside or in a tab ---------------------------------------------
    def widest_table(self) -> int:
        """Width (px) of the widest table of the study tabs (0: none)."""
        return max([w.view.width() for p in self.pages for w in p.tables] or [0])

    def _place_reference(self) -> None:
        """Table 2.1 beside the study tabs when both the widest study table and it fit whole, else
        in a tab of its own; beside, its column is never narrower than Table 2.1 (it was cut at
        "mean ± S")."""
        need = self.widest_table() + 40 + self.ref_width + self.splitter.handleWidth()
        beside = self.width() >= need
        if beside != self.reference_beside:
            self.reference_beside = beside
            if beside:
                i = self.tabs.indexOf(self.ref_tab_page)
                if i >= 0:
                    self.tabs.removeTab(i)
                self.side.show()
            else:
                self.side.hide()
                self.tabs.addTab(self.ref_tab_page, "Reference (Table 2.1)")
        sizes = self.splitter.sizes()
        if beside and sizes[1] < self.ref_width and sum(sizes) > self.ref_width:
            self.splitter.setSizes([sum(sizes) - self.ref_width, self.ref_width])

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        self._place_reference()

    # -- lookup (tests, the export of what is on screen) ------------------------------
    def shown_tables(self) -> list[QtReportTable]:
        """Every table widget of every tab and the side panel."""
        return [w for p in self.pages + [self.normal_page] for w in p.tables]

    def find_table(self, key: str) -> QtReportTable | None:
        return next((w for w in self.shown_tables() if w.table.key == key), None)


__all__ = ["FLAG_ROLE", "QtReportTable", "QtResultsView", "ReportTableModel", "StudyResults",
           "study_results", "table_notes"]
