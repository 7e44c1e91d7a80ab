"""A kinematic arm model that turns joint angles into the seven markers.

The inverse of :mod:`app.core.kinematics.angles`: given a subject (segment lengths,
marker offsets) and per-frame joint angles in the thesis convention, it
builds each segment frame from its parent (T_child = R · T_parent, R the
thesis z-x-y joint matrix) and places markers so that the thesis's body-axis
definitions give back exactly those frames.

World frame: right-handed, X to the subject's right, Y forward (the subject
faces +Y across the table), Z up, millimetres.  Trunk axes: x forward, y up,
z to the right, so that the arm hanging with the elbow flexed 90° forward and
the forearm neutral reads shoulder 0, elbow φ 90°, ψ 90°, wrist 0.

Two consequences of the thesis marker set that the model respects: the elbow
has no abduction (θ_elbow ≡ 0), and with markers 5 and 6 on the forearm side
of the wrist the wrist's third rotation is fixed by the marker geometry
(ψ_wrist ≡ 0 here; only marker-placement error makes it non-zero).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.core.kinematics.euler import zxy_matrix


@dataclass
class Subject:
    """Body dimensions (mm) and marker placement of one subject."""
    name: str = "S01"
    upper_arm_mm: float = 300.0        # marker 3 (shoulder) to marker 4 (elbow)
    forearm_mm: float = 260.0          # marker 4 to the wrist point M
    hand_mm: float = 80.0              # M to marker 7
    wrist_width_mm: float = 110.0      # marker 5 to marker 6 (the ruler; 11 cm in the study)
    m_ratio: float = 1.0 / 3.0         # M = (1 − r) P5 + r P6
    shoulder_xyz_mm: tuple = (350.0, 150.0, 450.0)   # marker 3 in the world at rest
    # markers 1, 2 relative to marker 3 in trunk axes (x fwd, y up, z right), mm
    marker2_offset: tuple = (0.0, -100.0, -180.0)
    marker1_offset: tuple = (0.0, 50.0, -180.0)
    #: the subject's own error in holding the standard position (degrees, thesis columns)
    standard_bias_deg: dict = field(default_factory=lambda: {"elbow_phi": 6.7})
    speed: float = 1.0                 # > 1: faster than nominal
    amplitude: float = 1.0             # scales the task's joint excursions


@dataclass
class Motion:
    """Per-frame joint angles in degrees (thesis convention) and trunk pose.

    trunk (F, 3): z-x-y Euler angles of the trunk frame relative to the world's
    trunk-at-rest frame (e.g. forward lean about the lateral axis = first angle).
    trunk_shift (F, 3): translation of the shoulder, mm.
    shoulder (F, 3): φ, θ, ψ; elbow (F, 2): φ, ψ; wrist (F, 2): φ, θ.
    """
    fps: float
    trunk: np.ndarray
    trunk_shift: np.ndarray
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    events: dict = field(default_factory=dict)   # name -> frame (e.g. "sync", "start", "end")

    @property
    def n_frames(self) -> int:
        return self.shoulder.shape[0]

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    def true_angles(self) -> np.ndarray:
        """(F, 8) in the order of the thesis columns (wrist ψ ≡ 0)."""
        F = self.n_frames
        return np.column_stack([self.shoulder, self.elbow, self.wrist, np.zeros(F)])


#: Rows of the trunk-at-rest frame in world coordinates: x forward, y up, z right.
TRUNK_REST = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def segment_frames_from_angles(motion: Motion) -> np.ndarray:
    """(F, 4, 3, 3) frames (rows = axes in world) of trunk, upper arm, forearm, hand."""
    F = motion.n_frames
    z = np.zeros(F)
    T0 = zxy_matrix(*motion.trunk.T) @ TRUNK_REST
    R1 = zxy_matrix(motion.shoulder[:, 0], motion.shoulder[:, 1], motion.shoulder[:, 2])
    R2 = zxy_matrix(motion.elbow[:, 0], z, motion.elbow[:, 1])
    R3 = zxy_matrix(motion.wrist[:, 0], motion.wrist[:, 1], z)
    T1 = R1 @ T0
    T2 = R2 @ T1
    T3 = R3 @ T2
    return np.stack([T0, T1, T2, T3], axis=1)


def markers_from_angles(subject: Subject, motion: Motion) -> np.ndarray:
    """The seven markers (F, 7, 3) in mm for a subject performing a motion."""
    T = segment_frames_from_angles(motion)
    T0, T1, T2, T3 = (T[:, i] for i in range(4))
    P3 = np.asarray(subject.shoulder_xyz_mm, float) + motion.trunk_shift
    off2 = np.asarray(subject.marker2_offset, float)
    off1 = np.asarray(subject.marker1_offset, float)
    P2 = P3 + np.einsum("k,fkj->fj", off2, T0)
    P1 = P3 + np.einsum("k,fkj->fj", off1, T0)
    x1, y1 = T1[:, 0], T1[:, 1]
    del x1
    P4 = P3 - subject.upper_arm_mm * y1
    M = P4 - subject.forearm_mm * T2[:, 1]
    e = -T2[:, 2]                          # direction P6 -> P5, so x2 comes out right
    r, w = subject.m_ratio, subject.wrist_width_mm
    P5 = M + r * w * e
    P6 = M - (1.0 - r) * w * e
    P7 = M - subject.hand_mm * T3[:, 1]
    return np.stack([P1, P2, P3, P4, P5, P6, P7], axis=1)
