"""Processing from the workbench window: start, live samples, cancel, results.

A mixin of :class:`app.widgets.main_window.MainWindow` (kept apart for
size); it uses the window's ``state``, ``labelling``, ``progress``,
``cancel_button``, ``actions_by_id``, ``_live_timer`` and ``_worker``.

One count of samples: the bar, the status bar and the reports count the
processed samples, the rows trial.json lists (``TrialResult.frames``); the
bar shows how many have arrived and the share of the engine's sweep done.
The bar is redrawn at most every PROGRESS_MS: a QProgressBar repaints at
once on every new value, and in a window holding an OpenGL view each such
repaint composes the whole window (measured under Xvfb: 58 ms a repaint,
5 s of a 13 s processing).

The engine's child process is started ahead (SPARE_DELAY_MS after a trial
is shown, and again after each processing): it does its imports while the
operator looks at the trial, so Process starts the work at once instead of
after 2-4 s of imports (:class:`app.workbench.processing.EngineChild`).
``ARMCAP_SPARE_ENGINE=0`` starts none (the GUI tests, where windows come and
go by the dozen).

Process all (and Study ▸ Process all ready trials) processes every trial that can be, the ones
without labels identified automatically as ``armcap study process`` identifies them
(:func:`app.workbench.study_process.entry_spec`); a trial of such a run the identification is not
sure of is not processed and is listed at the end as needing labels (:attr:`needs_labels`), while
Process this trial on one opens the guided labelling on it at once.

A stopped run writes nothing, so the view goes back to the trial as it is
on disk: the results it showed before (or none), the cursor where it is.
A processing that leaves nothing else unsaved saves the study's manifest
itself (as ``armcap study process`` does), so the study is not shown
unsaved for a change the engine made.
"""
from __future__ import annotations

import logging
import os
import time

from PySide6.QtCore import QTimer

from app.core.errors import ArmcapError
from app.core.kinematics.angles import COLUMNS
from app.widgets.main_files import study_lock_briefly
from app.workbench.trial_data import Results, results_from_run
from app.workbench.workers import ProcessWorker

log = logging.getLogger(__name__)
PROGRESS_MS = 250               # the progress bar is redrawn at most this often
SPARE_DELAY_MS = 1000           # a trial shown this long: the engine's next child is started


def progress_text(tid: str, samples: int, done: int, total: int) -> str:
    """The bar's text: the processed samples arrived so far (trial.json's count once done) and the share
    of the engine's work."""
    if total <= 0:
        return f"{tid}: starting the engine…"
    pct = int(100 * min(done, total) / total)
    return f"{tid}: {samples} sample{'' if samples == 1 else 's'} · {pct} %"


class ProcessingMixin:
    """The Process menu's work (see the module docstring)."""

    _spare_engine = None                # the EngineChild started ahead for the next Process
    #: the engine runs in a child process (False: on the worker thread, for a test that patches the engine)
    engine_isolated = True
    _closing = False                    # the window is closing: no child is started any more

    @property
    def processing(self) -> bool:
        return self._worker is not None

    def process_current(self) -> None:
        if self.state.trial is None:
            self.show_error("Nothing to process", "open a trial first")
            return
        self._start_processing([self.state.trial.entry])

    def process_all(self) -> list[str]:
        """Every trial that can be processed, those without labels identified automatically (see the
        module docstring); the ids started."""
        from app.widgets.new_study import process_ready
        return process_ready(self)

    def _start_processing(self, entries, process=None) -> ProcessWorker | None:
        if self._worker is not None:
            self.statusBar().showMessage("already processing; cancel first", 5000)
            return None
        why = self.labelling.refuse_processing(entries)
        if why is not None:                          # "": the operator chose to keep the saved label edits
            if why:
                self.show_error("Not processed", why)
            return None
        p = self.state.project
        engine, self._spare_engine = self._spare_engine, None
        w = ProcessWorker([(p, e) for e in entries], process=process, engine=engine, isolate=self.engine_isolated,
                          parent=self)
        w.trialStarted.connect(self._proc_started)
        w.progress.connect(self._proc_progress)
        w.samples.connect(self._proc_samples)
        w.trialDone.connect(self._proc_done)
        w.failed.connect(lambda tid, msg, tb: self.show_error(f"Processing {tid} failed", msg, tb))
        w.unsure.connect(self._proc_unsure)
        w.finishedAll.connect(self._proc_finished)
        w.finished.connect(w.deleteLater)
        self._worker = w
        self._ending_workers = getattr(self, "_ending_workers", set())
        self._ending_workers.add(w)
        w.finished.connect(lambda w=w: self._ending_workers.discard(w))
        self._proc_clean = not self.state.modified           # nothing else unsaved: save the manifest after
        self._proc_before = {}                                # trial id -> results shown before it was processed
        self._proc_batch = len(entries) > 1                   # unsure trials are listed at the end, not opened
        self.needs_labels: list[tuple[str, str]] = []         # (trial id, why) of the run's unsure trials
        self._proc_count = {"tid": "", "samples": set(), "done": 0, "total": 0}
        if getattr(self, "_progress_timer", None) is None:
            self._progress_timer = QTimer(self)
            self._progress_timer.setInterval(PROGRESS_MS)
            self._progress_timer.timeout.connect(self._show_progress)
        self.progress.setRange(0, 1)
        self.progress.setValue(0)
        self.progress.setFormat("starting the engine…")
        self._progress_timer.start()
        self.progress.show()
        self.cancel_button.show()
        self.cancel_button.setEnabled(True)
        self.actions_by_id["cancel"].setEnabled(True)
        self.actions_by_id["process"].setEnabled(False)
        self.actions_by_id["process_all"].setEnabled(False)
        self._proc_t0 = time.perf_counter()
        w.start()
        return w

    def prepare_engine(self, delay_ms: int | None = None) -> None:
        """Start the engine's next child process in ``delay_ms`` (default SPARE_DELAY_MS; see the module
        docstring)."""
        if os.environ.get("ARMCAP_SPARE_ENGINE", "1") == "0":
            return
        QTimer.singleShot(SPARE_DELAY_MS if delay_ms is None else int(delay_ms), self, self._start_spare_engine)

    def _start_spare_engine(self) -> None:
        spare = self._spare_engine
        if self._worker is not None or (spare is not None and spare.ready) or self._closing:
            return
        from app.workbench.logs import log_dir
        from app.workbench.processing import EngineChild
        try:
            self._spare_engine = EngineChild(str(log_dir()))
        except Exception:  # noqa: BLE001 - Process starts its own child then
            log.exception("the engine's child process could not be started ahead")
            self._spare_engine = None

    def stop_engine(self) -> None:
        """End every processing child: the running work is cancelled and waited for, the spare ended."""
        self._closing = True
        if self._worker is not None:
            self._worker.cancel()
        for w in list(getattr(self, "_ending_workers", ())):
            try:
                w.wait(10000)
            except RuntimeError:                         # deleted once its thread ended
                pass
        spare, self._spare_engine = self._spare_engine, None
        if spare is not None:
            spare.close()

    def cancel_processing(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            self.cancel_button.setEnabled(False)
            self.statusBar().showMessage("stopping at the next sample…")

    def _proc_started(self, tid: str, n: int, count: int) -> None:
        self.statusBar().showMessage(f"processing {tid} ({n + 1} of {count})…")
        self._proc_count = {"tid": tid, "samples": set(), "done": 0, "total": 0}
        self._show_progress()
        trial = self.state.trial
        if trial is not None and trial.id == tid:
            self._proc_before[tid] = trial.results
            conv = "thesis"
            res = Results(COLUMNS[conv], conv, trial.entry.m_ratio, trial.timeline.fps)
            res.live = True
            seeds_f0 = trial.entry.marks.get("start") if trial.results is None or not trial.results.n_samples \
                else int(trial.results.frames[0])
            tl = trial.timeline
            res.expected_s = (tl.n_frames[0] - 1 - (seeds_f0 or 0)) / max(tl.fps, 1.0)
            self.state.set_results(res)

    def _proc_progress(self, tid: str, done: int, total: int) -> None:
        self._proc_count.update(tid=tid, done=int(done), total=int(total))   # drawn by the timer

    def _show_progress(self) -> None:
        c = self._proc_count
        text = progress_text(c["tid"], len(c["samples"]), c["done"], c["total"])
        if c["total"] > 0 and (self.progress.maximum() != c["total"] or self.progress.value() != c["done"]):
            self.progress.setRange(0, c["total"])
            self.progress.setValue(min(c["done"], c["total"]))
        if self.progress.format() != text:
            self.progress.setFormat(text)

    @property
    def progress_samples(self) -> int:
        """The processed samples of the running trial arrived so far (the bar's count)."""
        return len(self._proc_count["samples"]) if getattr(self, "_proc_count", None) else 0

    def _proc_samples(self, tid: str, batch) -> None:
        if tid == self._proc_count["tid"]:
            self._proc_count["samples"].update(j for j, *_ in batch)
        trial = self.state.trial
        if trial is None or trial.id != tid or trial.results is None or not trial.results.live:
            return
        for _j, frame, xyz, ang in batch:
            trial.results.append(frame, xyz, ang)
        if not self._live_timer.isActive():
            self._live_timer.start()

    def _proc_done(self, tid: str, result, out) -> None:
        p = self.state.project
        entry = p.trial(tid) if p is not None else None
        reopen = False
        if entry is not None and out is not None:
            if entry.results is None:
                entry.results = p.store_path(out)
            if not entry.seeds and (result.ident.get("seeds") or {}).get("source") == "auto":
                from app.workbench.auto_labels import labels_folder    # where the engine wrote them
                entry.seeds = p.store_path(labels_folder(p, entry) / "seeds.csv")
            found = [int(o) for o in result.spec.offsets]     # an automatic offset, as write_entry keeps it
            reopen = found != list(entry.offsets)
            entry.offsets = found
            p.refresh_state(entry)
            self._record_processing(p)
            self.browser.update_trial(tid)
        trial = self.state.trial
        before = getattr(self, "_proc_before", {}).pop(tid, None)
        if trial is not None and trial.id == tid:
            self._live_timer.stop()
            if out is None:
                self.state.set_results(before)          # nothing written: the trial as it is on disk
                self.state.frameSettled.emit(self.state.frame)
            elif len(result.frames):
                self.state.set_results(results_from_run(result, fps=trial.timeline.fps,
                                                        m_ratio=trial.entry.m_ratio))
        if out is not None:
            self.labelling.trial_processed(tid)         # the new tracks replace any label session
        state = "stopped, nothing written: the trial as it is on disk" if out is None else f"written to {out}"
        seeded = [f"camera {c + 1} detection {how.split(' (')[0]}"
                  for c, how in enumerate(getattr(result.spec, "detect_source", None) or []) if how != "given"]
        self.statusBar().showMessage(f"{tid}: {len(result.frames)} samples, {state}"
                                     + "".join(f"; {x}" for x in seeded), 15000 if seeded else 10000)
        if reopen and trial is not None and trial.id == tid:
            self.open_trial(tid, self.state.frame)     # the timeline follows the offset the engine found

    def _proc_unsure(self, tid: str, why: str, offsets) -> None:
        """A trial without labels whose markers the identification could not tell apart: nothing is
        processed; the guided labelling opens on it (its first frames identified again there, the
        unsure markers highlighted) at the camera offset the engine found."""
        from app.widgets.study_browser import label_trial

        p = self.state.project
        entry = p.trial(tid) if p is not None else None
        if entry is None:
            return
        self.statusBar().showMessage(f"{tid}: not processed - {why}", 15000)
        moved = (offsets is not None and entry.offset_mode == "auto" and not entry.ratios
                 and len(offsets) == len(entry.offsets) and list(offsets) != list(entry.offsets))
        if moved:                                  # the timeline pairs the cameras as the identification did
            entry.offsets = [int(o) for o in offsets]
            self.state.mark_dirty()
        if getattr(self, "_proc_batch", False):    # one of many: listed when the run ends
            self.needs_labels.append((tid, why))
            return
        trial = self.state.trial
        if moved and trial is not None and trial.id == tid:
            def opened(t):
                if t == tid:
                    self.trialOpened.disconnect(opened)
                    self.labelling.set_mode(True)
            self.trialOpened.connect(opened)
            self.open_trial(tid, self.state.frame)
            return
        label_trial(self, tid)

    def _record_processing(self, project) -> None:
        """The entry learnt its results folder and offsets: saved at once when nothing else was unsaved
        (the engine's change needs no question), else the study is left unsaved with the rest."""
        if not self._proc_clean or project.root is None or getattr(self.autosave, "read_only", False):
            self.state.mark_dirty()
            return
        try:
            with study_lock_briefly(project.root):     # busy: left unsaved with the rest, never waited for
                project.save()                          # the study's record (study.json), read by every command
        except (ArmcapError, OSError) as err:
            log.warning("the study manifest was not saved after processing: %s", err)
            self.state.mark_dirty()
            return
        self.state.mark_saved()
        self.autosave.saved()

    def _proc_finished(self, cancelled: bool) -> None:
        self._worker = None
        if getattr(self, "_progress_timer", None) is not None:
            self._progress_timer.stop()
        self.progress.hide()
        self.cancel_button.hide()
        self.actions_by_id["cancel"].setEnabled(False)
        self.actions_by_id["process"].setEnabled(True)
        self.actions_by_id["process_all"].setEnabled(True)
        if cancelled:
            self.statusBar().showMessage("processing cancelled: nothing written, the view shows the trial as it "
                                         "is on disk", 8000)
        unsure = getattr(self, "needs_labels", [])
        if unsure and getattr(self, "_proc_batch", False):
            ids = ", ".join(t for t, _ in unsure)
            self.show_error(f"{len(unsure)} trial{' needs' if len(unsure) == 1 else 's need'} labels",
                            f"not processed, the identification was not sure of their markers: {ids}. Label "
                            "their first frames (the study browser's menu: Label the markers, or Edit ▸ Edit "
                            "labels), then process them.", "\n".join(f"{t}: {why}" for t, why in unsure))
        self.prepare_engine()                                # the next Process starts at once too
        self.processingFinished.emit(cancelled)
