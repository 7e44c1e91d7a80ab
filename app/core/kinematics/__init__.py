"""Kinematics: from the seven markers' 3-D points to the eight joint rotations.

* :mod:`.markers` — the arm's marker model (SPEC §1, §6): the wrist point M
  between markers 5 and 6 and the four segment frames (trunk, upper arm,
  forearm, hand), (F, 3, 3) rotation matrices;
* :mod:`.euler` — Euler angles of joint matrices with atan2 and gimbal-lock
  flags;
* :mod:`.angles` — the shoulder (3), elbow (2) and wrist (3) rotations in
  degrees, the initial deviation of the standard position, and the columns
  the arm's marker set cannot measure.

In: 3-D points (F, 7, 3) mm, NaN where missing.  Out: angles (F, 8) degrees
with flags.  The identification stage above uses the same body model to tell
whether a labelling is plausible.
"""
