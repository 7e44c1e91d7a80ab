"""Synchronisation: which frame of each camera belongs with which.

* :mod:`.offset` — the camera offset (frames of camera 2 after camera 1) from
  the motion energy of both videos around the sync event, with the score,
  the runner-up and a confidence (``confident``, ``weak``, ...), honestly;
* :mod:`.verify` — the offset verified (or refined) by the tracks: the
  triangulation residual at the lags around it;
* :mod:`.timeline` — one timeline for several cameras: a common frame (camera
  1's numbering) → each camera's own frame (offset and frame-rate ratio), or
  none where a camera has no frame.

In: videos (or their motion energies), tracks (F, M, 2) px.  Out: integer
offsets in frames, ratios, and the per-camera frame of every common frame.
"""
