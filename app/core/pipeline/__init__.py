"""The pipeline: a whole take from files to results, on top of every stage.

* :mod:`.process` — a take run: video → detect → identify and track →
  triangulate → angles, with progress, stop and results "live" per sample;
  its :class:`~.process.TrialSpec` says everything a run needs;
* :mod:`.runner` — from file names to a processed take (calibrations, seeds,
  the camera offset, the spec): what the command line, the demo and the
  workbench share;
* :mod:`.preflight` — a trial's inputs checked before the work;
* :mod:`.edited_trial` — a processed trial after the operator edited its 2-D
  tracks: 3-D points and angles recomputed, the folder written back;
* :mod:`.demo` — the generated demo study processed and measured against its
  truth.

In: two videos, two calibrations, seeds.  Out: a trial folder (trial.json,
points3d.csv, angles.csv, summary.csv, sync.json).
"""
