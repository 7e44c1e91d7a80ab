"""Processing from the workbench window: start, live samples, cancel, results.

A mixin of :class:`app.widgets.main_window.MainWindow` (kept apart for
size); it uses the window's ``state``, ``labelling``, ``progress``,
``cancel_button``, ``actions_by_id``, ``_live_timer`` and ``_worker``.
"""
from __future__ import annotations

import time

from app.core.kinematics.angles import COLUMNS
from app.workbench.trial_data import Results, results_from_run
from app.workbench.workers import ProcessWorker


class ProcessingMixin:
    """The Process menu's work (see the module docstring)."""

    @property
    def processing(self) -> bool:
        return self._worker is not None

    def process_current(self) -> None:
        if self.state.trial is None:
            self.show_error("Nothing to process", "open a trial first")
            return
        self._start_processing([self.state.trial.entry])

    def process_all(self) -> None:
        p = self.state.project
        if p is None or not p.trials:
            self.show_error("Nothing to process", "the project has no trials")
            return
        self._start_processing([t for t in p.trials if t.seeds])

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
        w = ProcessWorker([(p, e) for e in entries], process=process, parent=self)
        w.trialStarted.connect(self._proc_started)
        w.progress.connect(self._proc_progress)
        w.samples.connect(self._proc_samples)
        w.trialDone.connect(self._proc_done)
        w.failed.connect(lambda tid, msg, tb: self.show_error(f"Processing {tid} failed", msg, tb))
        w.finishedAll.connect(self._proc_finished)
        w.finished.connect(w.deleteLater)
        self._worker = w
        self.progress.setValue(0)
        self.progress.show()
        self.cancel_button.show()
        self.cancel_button.setEnabled(True)
        self.actions_by_id["cancel"].setEnabled(True)
        self.actions_by_id["process"].setEnabled(False)
        self.actions_by_id["process_all"].setEnabled(False)
        self._proc_t0 = time.perf_counter()
        w.start()
        return w

    def cancel_processing(self) -> None:
        if self._worker is not None:
            self._worker.cancel()
            self.cancel_button.setEnabled(False)
            self.statusBar().showMessage("stopping at the next sample…")

    def _proc_started(self, tid: str, n: int, count: int) -> None:
        self.statusBar().showMessage(f"processing {tid} ({n + 1} of {count})…")
        self.progress.setValue(0)
        trial = self.state.trial
        if trial is not None and trial.id == tid:
            conv = "thesis"
            res = Results(COLUMNS[conv], conv, trial.entry.m_ratio, trial.timeline.fps)
            res.live = True
            seeds_f0 = trial.entry.marks.get("start") if trial.results is None or not trial.results.n_samples \
                else int(trial.results.frames[0])
            tl = trial.timeline
            res.expected_s = (tl.n_frames[0] - 1 - (seeds_f0 or 0)) / max(tl.fps, 1.0)
            self.state.set_results(res)

    def _proc_progress(self, tid: str, done: int, total: int) -> None:
        self.progress.setMaximum(max(total, 1))
        self.progress.setValue(done)

    def _proc_samples(self, tid: str, batch) -> None:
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
            found = [int(o) for o in result.spec.offsets]     # an automatic offset, as write_entry keeps it
            reopen = found != list(entry.offsets)
            entry.offsets = found
            p.refresh_state(entry)
            self.state.mark_dirty()
            self.browser.update_trial(tid)
        trial = self.state.trial
        if trial is not None and trial.id == tid and len(result.frames):
            res = results_from_run(result, fps=trial.timeline.fps, m_ratio=trial.entry.m_ratio)
            self._live_timer.stop()
            self.state.set_results(res)
        if out is not None:
            self.labelling.trial_processed(tid)         # the new tracks replace any label session
        state = "stopped" if out is None else f"written to {out}"
        seeded = [f"camera {c + 1} detection {how.split(' (')[0]}"
                  for c, how in enumerate(getattr(result.spec, "detect_source", None) or []) if how != "given"]
        self.statusBar().showMessage(f"{tid}: {len(result.frames)} samples, {state}"
                                     + "".join(f"; {x}" for x in seeded), 15000 if seeded else 10000)
        if reopen and trial is not None and trial.id == tid:
            self.open_trial(tid, self.state.frame)     # the timeline follows the offset the engine found

    def _proc_finished(self, cancelled: bool) -> None:
        self._worker = None
        self.progress.hide()
        self.cancel_button.hide()
        self.actions_by_id["cancel"].setEnabled(False)
        self.actions_by_id["process"].setEnabled(True)
        self.actions_by_id["process_all"].setEnabled(True)
        if cancelled:
            self.statusBar().showMessage("processing cancelled", 8000)
        self.processingFinished.emit(cancelled)
