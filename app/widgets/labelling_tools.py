"""Labelling in the main window (SPEC §5): :func:`install_labelling_tools`.

"Edit labels" (Edit menu, overlay toolbar, Ctrl+E) puts a
:class:`~app.widgets.labelling.QtLabellingOverlay` into every camera's
video view, over the trial's own tracks (:class:`~app.workbench.label_session.TrialLabels`,
one per trial, kept until the project closes so unsaved edits survive
opening another trial).  The edits are commands on the window's undo stack
(``state.undo``): the Undo history dock lists them and the stack's clean
state is the window's unsaved flag.  After every edit the trial's 3-D
points and angles are recomputed and the plots, quality strip and overlays
follow; File ▸ Save writes the edited tracks back to the trial folder
(or, for a trial labelled from scratch, its seeds).

Keys while labelling (remappable in the settings, ``shortcuts/<id>``):

====================  =======================================================
1-7                   the marker number to place (both cameras)
click near a blob     label it; a drag moves a marker, snapped to the nearest
                      detected centroid (Alt/Shift: placed freely)
Delete                delete the selected marker here
H                     mark the chosen marker hidden here (again: unhide)
W                     swap: click a marker, W, click the other (S is the sync jump)
Ctrl+R / Ctrl+Shift+R re-track forward / backward from here (the samples'
                      markers are detected first, on a worker thread)
I                     identify the markers of the frame shown automatically
                      (and of the next sample on a seed frame)
Enter                 accept the automatic labels (one undo step)
====================  =======================================================

Identify (:mod:`app.widgets.labelling_auto`) runs the engine's automatic identification
(:func:`app.workbench.auto_labels.propose`: the same search as ``--seeds auto``) on the frame
shown of both cameras; a trial without seeds gets it by itself when the labelling opens.  The
proposal is drawn over the videos (``N auto``, the unsure markers in an orange ring, ``N ?``) and filled into the guided labelling: the banner
says what it found and which markers it could not tell apart; Enter places every proposed marker
but the unsure ones (those the operator labels, guided) as one undo step, and the labels keep
showing ``auto`` beside the operator's in the frame's summary.  Saved seeds of a trial labelled so
carry the identification's record beside them (``seeds.auto.json``).

Gap filling is in the Labelling dock (one panel per camera; the panel of the
camera last clicked is shown).  A banner in the overlay toolbar says what to
do next - during the guided first labelling of a trial without seeds, which
marker of which camera and frame.
"""
from __future__ import annotations

import logging

from PySide6.QtCore import QObject, Qt, QTimer, Signal
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QDockWidget, QTabWidget, QVBoxLayout, QWidget

from app.core.errors import ArmcapError
from app.core.ident import labels as L
from app.widgets import shortcuts
from app.widgets.fast_label import FastLabel
from app.widgets.labelling import QtLabellingOverlay
from app.widgets.labelling_auto import AutoIdentifyMixin
from app.widgets.labelling_panel import QtLabellingPanel
from app.workbench import auto_labels as AL
from app.workbench.label_session import TrialLabels, trial_detect_settings
from app.workbench.workers import FunctionWorker

log = logging.getLogger(__name__)
DOCK_WIDTH = 340            # px, the Labelling dock (the panels' widest)
PANEL_GUIDE = "Click a marker to select it, drag it to move it; label a blob with its number (1–7)."
HELP = ("1–7 number · click blob: label · drag: move (Alt/Shift free) · Del · H hide · W swap · "
        "Ctrl+R / Ctrl+Shift+R re-track · I identify · Enter accept · Ctrl+E leave")

#: action id -> (menu text, default shortcuts)
LABEL_ACTIONS = {
    "edit_labels": ("Edit &labels", "Ctrl+E"),
    **{f"label_marker_{m + 1}": (f"Place marker {L.marker_label(m)}", str(m + 1)) for m in range(7)},
    "label_delete": ("Delete the selected marker here", "Delete"),
    "label_hide": ("Hide / unhide the marker here", "H"),
    "label_swap": ("Swap labels (then click the other marker)", "W"),
    "label_retrack_fwd": ("Re-track forward from here", "Ctrl+R"),
    "label_retrack_back": ("Re-track backward from here", "Ctrl+Shift+R"),
    "label_identify": ("Identify the markers here (automatic)", "I"),
    "label_accept": ("Accept the automatic labels", "Return; Enter"),
}


class LabellingTools(AutoIdentifyMixin, QObject):
    """The window's labelling mode.  ``modeChanged(on)``; ``retrackDone(camera, pushed)`` after a
    re-track request was served (its detections ready and the Retrack pushed, or refused)."""

    modeChanged = Signal(bool)
    retrackDone = Signal(int, bool)

    def __init__(self, window):
        super().__init__(window)
        self.window = window
        self.state = window.state
        self.stack = window.state.undo
        self.sessions: dict[str, TrialLabels] = {}
        self.session: TrialLabels | None = None
        self.overlays: dict[int, QtLabellingOverlay] = {}
        self.panels: dict[int, QtLabellingPanel] = {}
        self.active = 0
        self.on = False
        self.proposals: dict[str, AL.Proposal] = {}      # per trial: the last automatic proposal
        self._job: FunctionWorker | None = None
        self._build()
        st = self.state
        st.trialChanged.connect(self._trial_changed)
        st.projectChanged.connect(self._project_changed)
        st.frameChanged.connect(self._frame_changed)
        for v in window.views:
            v.frameShown.connect(self._view_shown)

    # ------------------------------------------------------------------ widgets and actions
    def _build(self) -> None:
        w = self.window
        self.actions: dict[str, QAction] = {}
        for aid, (text, default) in LABEL_ACTIONS.items():
            a = QAction(text, w)
            a.setObjectName(f"action_{aid}")
            a.setShortcuts(shortcuts.load(w.settings, aid, default))
            a.setShortcutContext(Qt.ShortcutContext.WindowShortcut)
            w.addAction(a)
            self.actions[aid] = a
        A = self.actions
        A["edit_labels"].setCheckable(True)
        A["edit_labels"].setToolTip("edit the markers' labels in the videos (Ctrl+E)")
        A["edit_labels"].toggled.connect(self.set_mode)
        for m in range(7):
            A[f"label_marker_{m + 1}"].triggered.connect(lambda _=False, m=m: self.choose_marker(m))
        A["label_delete"].triggered.connect(lambda: self._on_active("delete_selected"))
        A["label_hide"].triggered.connect(lambda: self._on_active("hide_current"))
        A["label_swap"].triggered.connect(lambda: self._on_active("start_swap"))
        A["label_retrack_fwd"].triggered.connect(lambda: self._on_active("retrack", +1))
        A["label_retrack_back"].triggered.connect(lambda: self._on_active("retrack", -1))
        A["label_identify"].triggered.connect(lambda: self.identify())
        A["label_accept"].triggered.connect(self.accept)
        self._enable_keys(False)
        edit = _menu(w, "Edit")
        if edit is not None:
            edit.addSeparator()
            edit.addAction(A["edit_labels"])
            sub = edit.addMenu("Labels")
            for aid in LABEL_ACTIONS:
                if aid != "edit_labels":
                    sub.addAction(A[aid])
        bar = w.overlay_bar
        first = bar.actions()[0] if bar.actions() else None
        bar.insertAction(first, A["edit_labels"])          # first: never in the toolbar's overflow
        bar.insertSeparator(first)
        self.banner = FastLabel("", "M" * 40, bold=True)
        self.banner.setObjectName("labellingBanner")
        self.banner.setAttribute(Qt.WidgetAttribute.WA_StyledBackground, True)
        self.banner.setStyleSheet("background: #fff3c4; color: #202020;")
        self.banner.hide()
        lay = bar.parentWidget().layout() if bar.parentWidget() is not None else None
        if lay is not None and lay.indexOf(bar) >= 0:
            lay.insertWidget(lay.indexOf(bar) + 1, self.banner)     # a line of its own above the videos
        else:
            bar.addWidget(self.banner)
        self.tabs = QTabWidget()
        self.tabs.setObjectName("labellingTabs")
        self.tabs.currentChanged.connect(self._tab_changed)
        box = QWidget()
        lay = QVBoxLayout(box)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.tabs)
        self.dock = QDockWidget("Labelling", w)
        self.dock.setObjectName("labellingDock")
        self.dock.setWidget(box)
        self.dock.setAllowedAreas(Qt.DockWidgetArea.LeftDockWidgetArea | Qt.DockWidgetArea.RightDockWidgetArea)
        w.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, self.dock)
        self.dock.hide()

    def _enable_keys(self, on: bool) -> None:
        for aid, a in self.actions.items():
            if aid != "edit_labels":
                a.setEnabled(on)

    def _status(self, text: str, ms: int = 8000) -> None:
        self.window.statusBar().showMessage(text, ms)

    # ------------------------------------------------------------------ sessions
    def session_for(self, trial) -> TrialLabels:
        s = self.sessions.get(trial.id)
        if s is None:
            s = TrialLabels(trial, self)
            s.recomputed.connect(lambda s=s: self._recomputed(s))
            s.message.connect(self._status)
            self.sessions[trial.id] = s
        elif s.trial is not trial:
            s.attach(trial)
        return s

    def _recomputed(self, s: TrialLabels) -> None:
        if self.state.trial is not None and s.trial is self.state.trial:
            self.state.notify_results()
            self._update_banner()

    @property
    def modified(self) -> bool:
        return any(s.modified for s in self.sessions.values())

    # ------------------------------------------------------------------ the mode
    def set_mode(self, on: bool) -> None:
        on = bool(on)
        a = self.actions["edit_labels"]
        if on and self.state.trial is None:
            self._status("open a trial to edit its labels")
            on = False
        if a.isChecked() != on:
            a.setChecked(on)                     # comes back here
            return
        if on == self.on:
            return
        self.on = on
        self._teardown()
        if on:
            self._setup(self.state.trial)
        self._enable_keys(on and bool(self.overlays))
        self.dock.setVisible(on)
        self._labelling_layout(on)
        self.banner.setVisible(on)
        self.modeChanged.emit(on)

    def _labelling_layout(self, on: bool) -> None:
        """The Labelling dock shares the left column with the Study browser (a tab over it) while
        labelling, and the browser comes back on top after; the splitters' sizes are the window's
        (``main_layout.LayoutMixin._labelling_layout``)."""
        w = self.window
        browser = getattr(w, "browser_dock", None)
        if on:
            if browser is not None and browser.isVisible() and not browser.isFloating() \
                    and w.dockWidgetArea(browser) == Qt.DockWidgetArea.LeftDockWidgetArea:
                w.tabifyDockWidget(browser, self.dock)
            self.dock.show()
            self.dock.raise_()
            w.resizeDocks([self.dock], [DOCK_WIDTH], Qt.Orientation.Horizontal)
        elif browser is not None:
            browser.raise_()

    def _setup(self, trial) -> None:
        if trial is None:
            return
        try:
            s = self.session_for(trial)
        except ArmcapError as err:
            self.window.show_error("Cannot edit labels", str(err))
            return
        self.session = s
        for c in s.cameras:
            if c >= len(self.window.views):
                continue
            v = self.window.views[c]
            ov = QtLabellingOverlay(v.vb, s.store, c, self.stack, parent=self)
            ov.prepare_retrack = lambda i, d, go, c=c: self.prepare_retrack(c, i, d, go)
            ov.avoid_lines = lambda v=v: [v._overlay.stick] if v.overlays["stick"] and v._overlay.stick is not None \
                else []
            ov.activated.connect(lambda c=c: self.set_active(c))
            ov.message.connect(self._status)
            ov.selectionChanged.connect(lambda m: self.state.set_marker(m + 1 if m >= 0 else 0))
            self.overlays[c] = ov
            panel = QtLabellingPanel(ov)
            panel.help.setText(HELP)
            ov.guidanceChanged.connect(lambda _t: self._update_banner())      # after the panel's own text
            self.panels[c] = panel
            self.tabs.addTab(panel, v.label)
            v.set_labelling(True)
        if self.overlays:
            self.set_active(self.active if self.active in self.overlays else min(self.overlays))
        self._show_proposal(s)
        self._frame_changed(self.state.frame)
        for c in self.overlays:
            v = self.window.views[c]
            if v.shown is not None:
                self._view_shown(c, v.shown)
        self._enable_keys(self.on and bool(self.overlays))
        self._update_banner()
        if s.from_scratch and s.trial_id not in self.proposals and self._seeds_empty(s):
            QTimer.singleShot(0, lambda s=s: self._identify_first(s))

    def _teardown(self) -> None:
        for ov in self.overlays.values():
            ov.detach()
            ov.deleteLater()
        self.overlays = {}
        while self.tabs.count():
            w = self.tabs.widget(0)
            self.tabs.removeTab(0)
            w.deleteLater()
        self.panels = {}
        for v in self.window.views:
            if v.labelling:
                v.set_labelling(False)
        self.session = None

    def _trial_changed(self, trial) -> None:
        if trial is not None:
            for v, ds in zip(self.window.views, trial_detect_settings(trial)):
                v.set_detect_settings(ds)
            if trial.id in self.sessions:
                self.session_for(trial)                  # the reopened trial gets the session's labels
        if self.on:
            self._teardown()
            self._setup(trial)
            self._enable_keys(bool(self.overlays))

    def _project_changed(self, _p) -> None:
        self._teardown()
        self.proposals = {}
        for s in self.sessions.values():
            s.deleteLater()
        self.sessions = {}

    def trial_processed(self, trial_id: str) -> None:
        """Processing replaced a trial's tracks: its label session (and the undo steps on it) go."""
        self.proposals.pop(trial_id, None)
        s = self.sessions.pop(trial_id, None)
        if s is None:
            return
        if self.session is s:
            self._teardown()
        self.stack.clear()
        s.deleteLater()
        if self.on and self.state.trial is not None and self.state.trial.id == trial_id:
            self._setup(self.state.trial)

    def refuse_processing(self, entries) -> str | None:
        """Why processing these trials would lose label edits: a reason for unsaved edits; for saved
        edits the operator is asked once for all the trials (:meth:`ask_replace_edits`), and ``""`` when
        they are to be kept; None: processing may go on."""
        for e in entries:
            s = self.sessions.get(e.id)
            if s is not None and s.modified:
                return f"{e.id} has unsaved label edits: save them first (File ▸ Save) - processing replaces the tracks"
        edited = saved_edits(self.state.project, entries)
        if edited and not self.ask_replace_edits(edited):
            self._status("not processed: the saved label edits are kept")
            return ""
        return None

    def ask_replace_edits(self, edited: list[tuple[str, int]]) -> bool:
        """One question for every trial with saved label edits (``(id, edited points)``): replace them?"""
        from PySide6.QtWidgets import QMessageBox

        shown = "\n".join(f"{tid}: {n} point(s) edited" for tid, n in edited[:8]) + \
            (f"\n… and {len(edited) - 8} more trials" if len(edited) > 8 else "")
        r = QMessageBox.question(self.window, "Replace saved label edits?",
                                 f"Processing tracks these trials again from their seeds and replaces the label "
                                 f"edits saved in them:\n{shown}\n\nProcess anyway?",
                                 QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                                 QMessageBox.StandardButton.No)
        return r == QMessageBox.StandardButton.Yes

    def save_labels(self, root=None) -> list:
        """Write every trial's edited labels (before the project manifest is saved)."""
        out = []
        for s in self.sessions.values():
            out += s.save(root)
            self.window.browser.update_trial(s.trial_id)
        return out

    # ------------------------------------------------------------------ following the cursor
    def _frame_changed(self, f: int) -> None:
        if not self.overlays or self.state.trial is None:
            return
        tl = self.state.trial.timeline
        for c, ov in self.overlays.items():
            own = tl.own_frame(c, f)
            if own is None:
                ov.set_sample(None)
            else:
                ov.set_frame(own)
        self._update_banner()

    def _view_shown(self, camera: int, own: int) -> None:
        ov = self.overlays.get(camera)
        s = self.session
        if ov is None or s is None or s.has_detections(camera, own):
            return
        v = self.window.views[camera]
        blobs = v.blobs
        if blobs is not None:
            s.add_detections(camera, {own: blobs})
        elif v.image.image is not None:
            s.detect_image(camera, own, v.image.image)
        if ov.sample is not None and int(ov.state.track.frames[ov.sample]) == int(own):
            ov.refresh()

    # ------------------------------------------------------------------ gestures
    def set_active(self, camera: int) -> None:
        if camera not in self.overlays:
            return
        self.active = camera
        idx = self.tabs.indexOf(self.panels[camera])
        if idx >= 0 and self.tabs.currentIndex() != idx:
            self.tabs.setCurrentIndex(idx)
        self._update_banner()

    def _tab_changed(self, idx: int) -> None:
        w = self.tabs.widget(idx)
        for c, p in self.panels.items():
            if p is w and c != self.active:
                self.active = c
                self._update_banner()

    def choose_marker(self, m: int) -> None:
        for ov in self.overlays.values():
            ov.set_current_marker(m)

    def _on_active(self, method: str, *args) -> None:
        ov = self.overlays.get(self.active)
        if ov is not None:
            getattr(ov, method)(*args)

    def overlay(self, camera: int | None = None) -> QtLabellingOverlay | None:
        return self.overlays.get(self.active if camera is None else camera)

    def prepare_retrack(self, camera: int, i: int, direction: int, go) -> None:
        """Detect the markers of the samples a re-track reads (on a worker), then ``go()``."""
        s = self.session
        if s is None:
            return
        start, stop = s.retrack_range(camera, i, direction)
        todo = s.frames_to_detect(camera, start, stop)
        if not todo:
            self.retrackDone.emit(camera, bool(go()))
            return
        if self._job is not None:
            self._status("still detecting markers for the previous re-track")
            self.retrackDone.emit(camera, False)
            return
        job = FunctionWorker(lambda progress, should_stop: s.detect_frames(camera, todo, progress, should_stop),
                             name=f"detecting camera {camera + 1}'s markers", parent=self)
        job.progress.connect(lambda d, n: self._status(f"detecting camera {camera + 1}'s markers for the re-track: "
                                                       f"{d} / {n} frames", 3000))
        job.result.connect(lambda found: self._retrack_ready(s, camera, found, go))
        job.failed.connect(lambda msg, tb: (self.window.show_error("Re-track failed", msg, tb),
                                            self.retrackDone.emit(camera, False)))
        job.finished.connect(self._job_finished)
        job.finished.connect(job.deleteLater)
        self._job = job
        self._status(f"detecting camera {camera + 1}'s markers in {len(todo)} frames for the re-track…", 0)
        job.start()

    def _job_finished(self) -> None:
        self._job = None

    def _retrack_ready(self, s: TrialLabels, camera: int, found: dict, go) -> None:
        s.add_detections(camera, found)
        if self.sessions.get(s.trial_id) is not s:           # the project or the tracks changed meanwhile
            self.retrackDone.emit(camera, False)
            return
        ok = bool(go())
        self._status(self.stack.text(self.stack.index() - 1) if ok else "re-track not done", 8000)
        self.retrackDone.emit(camera, ok)

    def wait_for_jobs(self, ms: int = 10000) -> None:
        if self._job is not None:
            self._job.cancel()
            self._job.wait(ms)

    # ------------------------------------------------------------------ what to do next
    def guidance(self) -> str:
        s, trial = self.session, self.state.trial
        if s is None or trial is None or not self.overlays:
            return "Edit labels: this trial has no tracks to edit" if self.on else ""
        tl = trial.timeline
        order = [self.active] + [c for c in sorted(self.overlays) if c != self.active]
        for c in order:
            nxt = L.next_to_label(s.labels(c))
            if nxt is None:
                continue
            i, m = nxt
            own = int(s.labels(c).track.frames[i])
            f = tl.common_frame(c, own)
            if self.overlays[c].sample == i:
                return (f"Seeds · camera {c + 1}, frame {f}: click marker {L.marker_label(m)} "
                        f"(H if it is hidden here)")
            return f"Seeds · camera {c + 1}: go to frame {f} and label marker {L.marker_label(m)}"
        if s.from_scratch:
            return "Seeds complete: save (Ctrl+S), then process the trial (Ctrl+P) to track it"
        return f"Edit labels · camera {self.active + 1} · " + self.overlays[self.active].frame_summary()

    def _update_banner(self) -> None:
        if self.on:
            text = self.guidance()
            note = self.proposal_note()
            self.banner.setText(f"{note}  ·  {text}" if note else text)
            guide = text if text.startswith("Seeds") else PANEL_GUIDE
            for p in self.panels.values():           # (the panel's own text speaks of one camera's frames)
                if p.guide.text() != guide:
                    p.guide.setText(guide)


def saved_edits(project, entries) -> list[tuple[str, int]]:
    """``(trial id, edited points)`` of the entries whose results folder holds saved label edits: the
    rule ``armcap study process`` and ``armcap process --out`` refuse by
    (:func:`app.core.formats.saved_edits.saved_edits`)."""
    from app.core.formats.saved_edits import edited_count
    from app.core.formats.saved_edits import saved_edits as folder_edits
    from app.workbench.study_process import results_folder

    out = []
    for e in entries:
        ed = folder_edits(results_folder(project, e)) if project is not None else None
        if ed is not None:
            out.append((e.id, edited_count(ed)))
    return out


def _menu(window, title: str):
    want = title.replace("&", "").lower()
    for a in window.menuBar().actions():
        m = a.menu()
        if m is not None and a.text().replace("&", "").lower() == want:
            return m
    return None


def install_labelling_tools(window) -> LabellingTools:
    """Add labelling to a :class:`~app.widgets.main_window.MainWindow` (``window.labelling``)."""
    tools = LabellingTools(window)
    window.labelling = tools
    return tools


__all__ = ["LabellingTools", "install_labelling_tools", "LABEL_ACTIONS"]
