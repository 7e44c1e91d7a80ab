"""The files a processed trial is written to and read back from.

* :mod:`.results` — a take's result files: points3d.csv (mm, residuals,
  status, ``over_gate``), angles.csv (degrees, flags), summary.csv, the 2-D
  tracks;
* :mod:`.trial_folder` — a processed trial folder (trial.json and its
  results) or a study folder (study.json) read back into arrays, and written;
* :mod:`.export` — data exports: CSV, C3D, OpenSim TRC / MOT, DLTdv8;
* :mod:`.c3d` — C3D import: 3-D markers, labels, rate, units, with gaps.

Every file carries its units and conventions.  Sits above the stages whose
results it writes; the stages never import it.
"""
