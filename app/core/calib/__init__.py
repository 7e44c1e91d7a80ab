"""Calibration: the cameras' geometry, from control points to 3-D points.

* :mod:`.dlt` — the 11-parameter DLT (SPEC §2): control points (N ≥ 6, 3-D in
  object units, not coplanar) and their pixels (N, 2) → 11 coefficients, and
  the projection back (3-D → pixels);
* :mod:`.distortion` — the optional lens-distortion terms of the extended DLT;
* :mod:`.calibration` — a camera's :class:`~.calibration.Calibration`: the
  model, its parameters, the evidence (per-point residuals, RMS px), units,
  image size, and its JSON file;
* :mod:`.checks` — the inputs and uses of a calibration checked (five control
  points, a coplanar frame, units, image size, the cameras' order);
* :mod:`.triangulate` — 3-D reconstruction from N ≥ 2 calibrated cameras
  (SPEC §3): 2-D points (F, M, 2) px per camera → 3-D points (F, M, 3) in the
  calibration's units with each point's residual (px and mm) and why a point
  is missing.

The stages above use it both ways: projecting to predict where a marker is
seen, triangulating to measure where it is.
"""
