"""The study: what a set of processed trials says together (SPEC §7).

* :mod:`.ranges` — range and arc of each rotation per trial, per subject ×
  task, mean and SD over subjects, performance time, the study-wide required
  range and arc, the normal range of motion beside them;
* :mod:`.erroranalysis` — the measurement system's own error (the 5–6 ruler,
  the static error, thesis Tables 4.5–4.8);
* :mod:`.tasks` — the task list a new study starts with, and task labels;
* :mod:`.batch` — one job per trial run in parallel, with progress and stop.

In: angles (F, 8) degrees and 3-D points per trial.  Out: tables of degrees
and seconds.
"""
