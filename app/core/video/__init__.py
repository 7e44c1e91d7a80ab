"""Video: frame-exact reading of each camera's recording.

* :mod:`.source` — a video file or an image folder as frames by 0-based
  number (indexed by presentation timestamp, never by metadata): grey
  ``(H, W)`` uint8 frames, their times in seconds, and the timing findings
  (dropped, duplicated frames, a variable rate);
* :mod:`.probe` — what a video holds, as a JSON-able dict (``armcap probe``);
* :mod:`.fields` — interlacing: line-doubled frames, woven frames, the field
  parity in the motion;
* :mod:`.motion` — the motion energy of a video per frame step (the evidence
  the camera offset is found from) and its field-parity pattern;
* :mod:`.prefetch` — decoding ahead of the tracking loop on a thread;
* :mod:`.writer` — frames written to MJPG/AVI or H.264/MP4 (the generated
  scenes, exports).
"""
