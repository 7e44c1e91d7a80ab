"""Detection: bright markers found in one grey frame (SPEC §4).

* :mod:`.settings` — the detection settings (threshold 0..255, blob sizes in
  px², the background model), validated and saved with a trial, and the
  result :class:`~.settings.Detections` (blob centres u, v px, areas, sizes);
* :mod:`.blobs` — the detector of a whole frame (threshold, connected blobs,
  intensity-weighted centroids, a local background where asked);
* :mod:`.windows` — the tracking loop's detection inside windows around
  predicted positions, one labelling pass per frame (compiled);
* :mod:`.suggest` — detection settings suggested from where the markers are
  (the operator's seeds or guesses), when the defaults fail them;
* :mod:`.control_points` — the control markers of a calibration image found
  near the operator's guesses.

In: a grey ``(H, W)`` uint8 frame.  Out: blob centres (N, 2) px, u right and v
down, the top-left pixel's centre at (0, 0).
"""
