"""Identification: which blob is which marker, in every camera and every sample.

* :mod:`.markerset` — the marker-set model (names, rigid segments, triangles,
  plausible angular speeds, joint ranges), one JSON file per set;
* :mod:`.take` — the take state handed around and the sweeps that label it:
  each camera seeded on its own frames, tracked forward and backward from
  there, with the cameras checking one another wherever they pair;
* :mod:`.predict` — each marker predicted in 3-D from the take's trusted
  history (both cameras) and projected into each view for its tracker;
* :mod:`.crosscheck` — per-sample checks that use both cameras (recovery
  through the other camera, consistency, a 3-D search for lost markers);
* :mod:`.exchange` — label exchanges caught by any cue that sees them (a
  mirrored marker triangle, a rigid distance, the reprojection residual),
  decided over the candidates' total cost (over a window of samples when one
  sample cannot tell), or the point made ``ambiguous``;
* :mod:`.merges` — merged blobs, and lost markers seen through the other camera;
* :mod:`.fastcheck` — the usual sample's checks in one compiled call;
* :mod:`.gates` — residual gates in px and mm.

The thesis's predictor (SPEC §5) stays selectable as the baseline
(``TrackSettings(method="thesis")``).
"""
