"""The eight joint rotations of shoulder, elbow and wrist (SPEC §6).

Default convention ``"thesis"``: intrinsic z-x-y Euler angles of the joint
matrices R1 = T1 T0ᵀ, R2 = T2 T1ᵀ, R3 = T3 T2ᵀ (see :mod:`app.core.kinematics.euler`),
with the thesis's clinical meaning:

* shoulder φ > 0 flexion (< 0 extension); θ < 0 abduction (> 0 adduction);
  ψ > 0 inward rotation (< 0 outward)
* elbow φ flexion; ψ − 90° forearm rotation, > 0 pronation, < 0 supination
  (θ is zero by the marker model and not reported)
* wrist φ > 0 flexion (< 0 extension); θ > 0 ulnar deviation (< 0 radial);
  ψ inward / outward rotation

Alternative ``"isb"``: the sequences recommended by Wu et al. (2005) applied
to the same segment frames — humerus relative to trunk Y-X-Y (plane of
elevation, elevation, axial rotation), forearm relative to humerus Z-X-Y
(flexion, carrying angle, pronation), hand relative to forearm Z-X-Y
(flexion, deviation, rotation).  The marker set is the thesis's, not ISB's
bony landmarks, so these are ISB *sequences* on thesis frames; the output
says so.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from app.core.kinematics import euler, markers

CONVENTIONS = ("thesis", "isb")

THESIS_COLUMNS = ["shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow_phi", "elbow_psi",
                  "wrist_phi", "wrist_theta", "wrist_psi"]
ISB_COLUMNS = ["shoulder_plane_of_elevation", "shoulder_elevation", "shoulder_axial_rotation",
               "elbow_flexion", "elbow_carrying_angle", "elbow_pronation",
               "wrist_flexion", "wrist_deviation", "wrist_rotation"]
COLUMNS = {"thesis": THESIS_COLUMNS, "isb": ISB_COLUMNS}

#: Clinical meaning: column -> (meaning of positive, meaning of negative, offset)
#: where the clinical value is ``angle − offset`` (elbow ψ − 90° is forearm rotation).
CLINICAL = {
    "shoulder_phi": ("flexion", "extension", 0.0),
    "shoulder_theta": ("adduction", "abduction", 0.0),
    "shoulder_psi": ("inward rotation", "outward rotation", 0.0),
    "elbow_phi": ("flexion", "extension", 0.0),
    "elbow_psi": ("pronation", "supination", 90.0),
    "wrist_phi": ("flexion", "extension", 0.0),
    "wrist_theta": ("ulnar deviation", "radial deviation", 0.0),
    "wrist_psi": ("inward rotation", "outward rotation", 0.0),
    "shoulder_plane_of_elevation": ("plane of elevation (anterior)", "plane of elevation (posterior)", 0.0),
    "shoulder_elevation": ("elevation", "elevation (negative)", 0.0),
    "shoulder_axial_rotation": ("internal rotation", "external rotation", 0.0),
    "elbow_flexion": ("flexion", "hyperextension", 0.0),
    "elbow_carrying_angle": ("carrying angle +", "carrying angle −", 0.0),
    "elbow_pronation": ("pronation", "supination", 90.0),
    "wrist_flexion": ("flexion", "extension", 0.0),
    "wrist_deviation": ("ulnar deviation", "radial deviation", 0.0),
    "wrist_rotation": ("rotation +", "rotation −", 0.0),
}

#: Nominal angles in the standard position (elbow 90° flexed, forearm neutral).
NOMINAL = {"elbow_phi": 90.0, "elbow_psi": 90.0, "elbow_flexion": 90.0, "elbow_pronation": 90.0}

CONVENTION_TEXT = {
    "thesis": "thesis: intrinsic z-x-y Euler angles (phi about z, theta about new x, psi about newest y) "
              "of R1=T1*T0^T, R2=T2*T1^T, R3=T3*T2^T; rows of T = segment unit axes; degrees",
    "isb": "isb: Wu et al. 2005 sequences (shoulder Y-X-Y, elbow Z-X-Y, wrist Z-X-Y) of the distal "
           "segment relative to the proximal, on the thesis's marker-defined frames; degrees",
}

FLAG_COLUMNS = ["gimbal_shoulder", "gimbal_elbow", "gimbal_wrist", "degenerate_trunk",
                "degenerate_upper_arm", "degenerate_forearm", "degenerate_hand", "missing", "filled"]


@dataclass
class JointAngles:
    """Angles (F, K) in degrees with their names, convention and per-frame flags.

    gimbal (F, 3) shoulder/elbow/wrist; degenerate (F, 4) per segment;
    missing (F,) a marker was absent — the rotations that need it are NaN,
    the others are kept (wrist angles survive a missing trunk marker); filled (F,) a
    gap-filled marker was used.  ``offset`` (K,) is the initial deviation
    already subtracted (None for raw angles).
    """
    values: np.ndarray
    columns: list[str]
    convention: str
    gimbal: np.ndarray
    degenerate: np.ndarray
    missing: np.ndarray
    filled: np.ndarray
    offset: np.ndarray | None = None
    m_ratio: float = markers.DEFAULT_M_RATIO
    notes: list[str] = field(default_factory=list)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.values[:, self.columns.index(name)]

    @property
    def n_frames(self) -> int:
        return self.values.shape[0]

    def flags_table(self) -> np.ndarray:
        """(F, 9) int 0/1 in the order of FLAG_COLUMNS."""
        return np.column_stack([self.gimbal, self.degenerate, self.missing, self.filled]).astype(int)

    @property
    def description(self) -> str:
        text = CONVENTION_TEXT[self.convention]
        if self.offset is not None:
            text += "; initial deviation subtracted"
        return text


def joint_angles(P: np.ndarray, m_ratio: float = markers.DEFAULT_M_RATIO, convention: str = "thesis",
                 filled: np.ndarray | None = None, gimbal_deg: float = euler.GIMBAL_DEG) -> JointAngles:
    """The joint rotations from markers P (F, 7, 3).

    ``filled`` (F, 7) bool marks gap-filled marker samples; frames that use
    one are flagged.  Angles are unwrapped along time (continuity), so a
    rotation passing ±180° does not jump.
    """
    if convention not in CONVENTIONS:
        from app.core.errors import ArmcapError
        raise ArmcapError(f"unknown angle convention '{convention}'; choose {' or '.join(CONVENTIONS)}")
    P = np.asarray(P, dtype=float)
    seg = markers.segment_frames(P, m_ratio)
    F = P.shape[0]
    if convention == "thesis":
        # only the five entries the z-x-y extraction needs, per joint: (3, F) each
        e = markers.joint_entries(seg.axes, [(1, 2), (1, 0), (1, 1), (0, 2), (2, 2)])
        phi, theta, psi, g = euler.zxy_from_entries(*e, gimbal_deg=gimbal_deg)
        values = np.column_stack([phi[0], theta[0], psi[0], phi[1], psi[1], phi[2], theta[2], psi[2]])
        gim = g.T
    else:
        R = markers.joint_matrices(seg.T)               # (F, 3, 3, 3)
        Ra = np.swapaxes(R, -1, -2)                     # active rotations, distal relative to proximal
        sh, g0 = euler.active_euler(Ra[:, 0], "YXY", gimbal_deg)
        el, g1 = euler.active_euler(Ra[:, 1], "ZXY", gimbal_deg)
        wr, g2 = euler.active_euler(Ra[:, 2], "ZXY", gimbal_deg)
        values = np.column_stack([sh, el, wr])
        gim = np.column_stack([g0, g1, g2])
    values = euler.unwrap_deg(values)
    missing = ~np.all(np.isfinite(P), axis=(1, 2))
    gim = gim & ~missing[:, None]
    fl = np.zeros(F, bool) if filled is None else np.any(np.asarray(filled, bool), axis=1)
    return JointAngles(values=values, columns=list(COLUMNS[convention]), convention=convention,
                       gimbal=gim, degenerate=seg.degenerate & ~missing[:, None], missing=missing,
                       filled=fl, m_ratio=m_ratio)


def initial_deviation(standard: JointAngles) -> np.ndarray:
    """Initial deviation (K,) degrees: the median over the standard-position
    recording of (angle − nominal), wrapped to (−180, 180]."""
    nominal = np.array([NOMINAL.get(c, 0.0) for c in standard.columns])
    ok = ~standard.missing
    if not ok.any():
        from app.core.errors import ArmcapError
        raise ArmcapError("the standard-position recording has no frame with all seven markers")
    d = standard.values[ok] - nominal
    d = (d + 180.0) % 360.0 - 180.0
    return np.median(d, axis=0)


def apply_deviation(angles: JointAngles, offset: np.ndarray) -> JointAngles:
    """Corrected angles = raw − initial deviation (SPEC §6)."""
    if angles.offset is not None:
        raise ValueError("initial deviation already subtracted")
    offset = np.asarray(offset, dtype=float)
    return replace(angles, values=angles.values - offset, offset=offset.copy())


def clinical(angles: JointAngles, column: str) -> np.ndarray:
    """The clinical value of one column (e.g. forearm rotation = elbow ψ − 90°)."""
    return angles[column] - CLINICAL[column][2]


#: Rotations the arm7 marker set cannot measure, with the reason (said once in the window, "—" in tables).
_ARM7_UNMEASURABLE = {
    "wrist_psi": "wrist ψ (rotation about the hand's long axis) cannot be measured with this marker set: the "
                 "forearm and hand frames share markers 5 and 6, so the wrist has only two measured degrees of "
                 "freedom (φ, θ) and ψ follows from them (0° when 4-M and M-7 are square to 5-6)",
    "wrist_rotation": "wrist rotation cannot be measured with this marker set: the forearm and hand frames share "
                      "markers 5 and 6, so the wrist has only two measured degrees of freedom",
    "elbow_carrying_angle": "the elbow carrying angle is 0° by the marker model (the forearm frame is built on "
                            "the elbow marker and the wrist point M)",
}


def unmeasurable_columns(marker_set=None) -> dict[str, str]:
    """The angle columns a marker set cannot measure -> the reason (one sentence).

    ``marker_set``: a :class:`app.core.ident.markerset.MarkerSet` (or anything with an
    ``angles`` attribute), None for the default arm7 set.  Sets that define no joint
    angles have no columns, so nothing to leave out: ``{}``.  The values of these
    columns are still computed (and written to angles.csv); views and reports show
    them as "—" / not at all.
    """
    kind = "arm7" if marker_set is None else getattr(marker_set, "angles", None)
    return dict(_ARM7_UNMEASURABLE) if kind == "arm7" else {}
