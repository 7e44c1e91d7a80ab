"""The measurement engine: arrays in, arrays out; no Qt imports, ever.

Conventions used throughout (restated in every output file):

* Markers are numbered 1..7 (SPEC §1); arrays index them 0..6 on a
  ``marker`` axis.  3-D points: ``(F, 7, 3)`` in object units (mm unless a
  file says otherwise).  2-D points: ``(F, 7, 2)`` pixels ``(u, v)``.
* Pixel coordinates: ``u`` = column to the right, ``v`` = row downwards,
  the centre of the top-left pixel is ``(0, 0)``.
* A missing value is NaN, with the reason kept beside it; never made up.
* Angles are in degrees unless a name ends in ``_rad``.
"""
