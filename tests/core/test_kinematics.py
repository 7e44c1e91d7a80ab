"""Reconstruction, segment frames and joint angles against generated truth."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.core.calib.triangulate import REASON_FEW_CAMERAS, reconstruct
from app.core.kinematics import angles as A
from app.core.kinematics.euler import zxy_angles, zxy_matrix
from app.core.kinematics.markers import joint_matrices, segment_frames
from app.core.synthetic.arm import Subject, markers_from_angles
from app.core.synthetic.cameras import thesis_cameras
from app.core.synthetic.motions import TASKS, make_subjects, standard_motion, task_motion

FIELD_MM = 800.0


@pytest.fixture(scope="module")
def takes():
    out = []
    for subj in make_subjects(3, seed=11):
        for task in TASKS:
            m = task_motion(task, subj, rng=np.random.default_rng(len(out)))
            out.append((subj, m, markers_from_angles(subj, m)))
    return out


def test_angles_markers_angles_round_trip(takes):
    for subj, motion, P in takes:
        ang = A.joint_angles(P, subj.m_ratio)
        assert np.abs(ang.values - motion.true_angles()).max() < 1e-6
        assert not ang.gimbal.any() and not ang.degenerate.any() and not ang.missing.any()


def test_euler_extraction_all_quadrants():
    rng = np.random.default_rng(0)
    a = np.c_[rng.uniform(-179, 179, 2000), rng.uniform(-89, 89, 2000), rng.uniform(-179, 179, 2000)]
    back, gim = zxy_angles(zxy_matrix(*a.T))
    np.testing.assert_allclose(back, a, atol=1e-9)
    _, g = zxy_angles(zxy_matrix(10.0, 85.0, 20.0))
    assert bool(g) and not gim[np.abs(a[:, 1]) < 79].any()


def test_frames_orthonormal_right_handed(takes):
    for subj, _, P in takes[:3]:
        T = segment_frames(P, subj.m_ratio).T
        I = np.einsum("fsij,fskj->fsik", T, T)
        np.testing.assert_allclose(I, np.broadcast_to(np.eye(3), I.shape), atol=1e-12)
        np.testing.assert_allclose(np.linalg.det(T), 1.0, atol=1e-12)


def test_projection_reconstruction_exact(takes):
    cams = thesis_cameras()
    for _, _, P in takes:
        uv = np.stack([c.project(P) for c in cams])
        assert np.all((uv >= 0) & (uv[..., 0:1] < 640) & (uv[..., 1:2] < 480))
        rec = reconstruct([c.L for c in cams], uv)
        assert np.abs(rec.xyz - P).max() < 1e-9 * FIELD_MM
        assert np.nanmax(rec.residual_px) < 1e-8
        assert np.all(rec.n_cameras == 2)


def test_three_cameras_and_gaps():
    cams = thesis_cameras() + [thesis_cameras(separation_deg=100)[1]]
    subj = Subject()
    P = markers_from_angles(subj, task_motion("fork", subj))
    uv = np.stack([c.project(P) for c in cams])
    uv[0, 10, 3] = np.nan             # camera 1 misses the elbow in frame 10: 2 cameras left
    uv[0, 20, 6] = np.nan
    uv[1, 20, 6] = np.nan             # frame 20 hand seen by one camera only: a gap
    rec = reconstruct([c.L for c in cams], uv)
    assert rec.n_cameras[10, 3] == 2 and np.abs(rec.xyz[10, 3] - P[10, 3]).max() < 1e-8
    assert np.all(np.isnan(rec.xyz[20, 6])) and rec.reason[20, 6] == REASON_FEW_CAMERAS
    assert np.isnan(rec.residual_px[20, 6]) and rec.n_cameras[20, 6] == 1
    others = np.ones(P.shape[:2], bool)
    others[20, 6] = False
    assert np.abs(rec.xyz[others] - P[others]).max() < 1e-8
    ang = A.joint_angles(rec.xyz)
    # the hand marker is gone: the wrist's three rotations are gaps, shoulder and elbow are not
    assert ang.missing[20] and not ang.missing[19]
    assert np.all(np.isnan(ang.values[20, 5:])) and np.all(np.isfinite(ang.values[20, :5]))


def test_noise_figures_at_thesis_geometry(takes):
    """σ = 0.1 px pixel noise: 3-D RMS < 0.4 mm and each angle's RMS < 0.4°."""
    cams = thesis_cameras()
    rng = np.random.default_rng(42)
    e3, ea = [], []
    for subj, motion, P in takes:
        uv = np.stack([c.project(P) for c in cams])
        rec = reconstruct([c.L for c in cams], uv + rng.normal(0, 0.1, uv.shape))
        e3.append(np.linalg.norm(rec.xyz - P, axis=-1).ravel())
        ea.append(A.joint_angles(rec.xyz, subj.m_ratio).values - motion.true_angles())
    rms3 = np.sqrt(np.mean(np.concatenate(e3) ** 2))
    rmsa = np.sqrt(np.mean(np.concatenate(ea) ** 2, axis=0))
    print(f"3-D RMS {rms3:.3f} mm; angle RMS " + ", ".join(f"{c} {v:.3f}" for c, v in zip(A.THESIS_COLUMNS, rmsa)))
    assert 0.1 < rms3 < 0.4
    assert np.all(rmsa < 0.4)


def test_scipy_agrees_with_thesis_extraction(takes):
    subj, _, P = takes[4]
    R = joint_matrices(segment_frames(P, subj.m_ratio).T)
    ang = A.joint_angles(P, subj.m_ratio)
    for j, cols in enumerate(([0, 1, 2], [3, None, 4], [5, 6, 7])):
        ref = Rotation.from_matrix(np.swapaxes(R[:, j], 1, 2)).as_euler("ZXY", degrees=True)
        for k, c in enumerate(cols):
            if c is not None:
                d = (ang.values[:, c] - ref[:, k] + 180) % 360 - 180
                assert np.abs(d).max() < 1e-6


def test_degenerate_elbow_flagged():
    subj = Subject()
    m = standard_motion(subj, seconds=0.5)
    m.elbow[:, 0] = 0.5                   # elbow (almost) straight: z1 undefined
    ang = A.joint_angles(markers_from_angles(subj, m))
    assert ang.degenerate[:, 1].all() and not ang.degenerate[:, [0, 2, 3]].any()


def test_initial_deviation():
    subj = Subject(standard_bias_deg={"elbow_phi": 6.7, "shoulder_phi": -2.0})
    std = A.joint_angles(markers_from_angles(subj, standard_motion(subj, rng=np.random.default_rng(2))))
    off = A.initial_deviation(std)
    assert off[A.THESIS_COLUMNS.index("elbow_phi")] == pytest.approx(6.7, abs=0.1)
    assert off[0] == pytest.approx(-2.0, abs=0.1)
    m = task_motion("drinking", subj)
    raw = A.joint_angles(markers_from_angles(subj, m))
    corr = A.apply_deviation(raw, off)
    np.testing.assert_allclose(corr.values, raw.values - off)
    assert "initial deviation subtracted" in corr.description
    # the thesis's own example: minimum 78.3° raw with an offset of 6.7° -> 71.6°
    assert 78.3 - 6.7 == pytest.approx(71.6)


def test_isb_convention(takes):
    subj, _, P = takes[0]
    isb = A.joint_angles(P, subj.m_ratio, convention="isb")
    th = A.joint_angles(P, subj.m_ratio)
    assert isb.columns == A.ISB_COLUMNS and "Wu et al. 2005" in isb.description
    # elbow and wrist share the Z-X-Y sequence with the thesis
    np.testing.assert_allclose(isb["elbow_flexion"], th["elbow_phi"], atol=1e-9)
    np.testing.assert_allclose(isb["elbow_pronation"], th["elbow_psi"], atol=1e-9)
    np.testing.assert_allclose(isb["elbow_carrying_angle"], 0.0, atol=1e-9)
    np.testing.assert_allclose(isb["wrist_flexion"], th["wrist_phi"], atol=1e-9)
    # shoulder Y-X-Y reproduces the same joint matrix
    R = joint_matrices(segment_frames(P, subj.m_ratio).T)[:, 0]
    back = Rotation.from_euler("YXY", isb.values[:, :3], degrees=True).as_matrix()
    np.testing.assert_allclose(back, np.swapaxes(R, 1, 2), atol=1e-9)
