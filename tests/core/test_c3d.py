"""The real racing recording: import, mapping, frames, angles, gaps."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from app.core.errors import ArmcapError, InputFileError
from app.core.formats.c3d import map_markers, parse_marker_map, read_c3d
from app.core.kinematics.angles import joint_angles
from app.core.kinematics.markers import joint_matrices, segment_frames

# Documented choice (see README): the thesis's trunk markers 1, 2 are two
# scapula markers; 7 the glove marker on the hand's back.
RACING_MAP = "1=ScapulaR2,2=ScapulaR3,3=AcromionR,4=LateralEpicondyleR,5=RadialStyloidR,6=UlnarStyloidR,7=GloveR1"


@pytest.fixture(scope="module")
def racing(racing_c3d):
    c = read_c3d(racing_c3d)
    return c, map_markers(c, parse_marker_map(RACING_MAP))


def test_import(racing):
    c, P = racing
    assert P.shape == (700, 7, 3) and c.rate_hz == pytest.approx(69.9926, abs=1e-3)
    assert c.source_units == "m"
    # acromion ~ 1 m from the origin, stored in mm
    assert 200 < np.nanmedian(np.linalg.norm(P[:, 2], axis=1)) < 3000


def test_frames_orthonormal_right_handed(racing):
    _, P = racing
    T = segment_frames(P).T
    ok = np.all(np.isfinite(T), axis=(1, 2, 3))
    assert ok.sum() > 500
    I = np.einsum("fsij,fskj->fsik", T[ok], T[ok])
    np.testing.assert_allclose(I, np.broadcast_to(np.eye(3), I.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(T[ok]), 1.0, atol=1e-12)


def test_angles_match_scipy(racing):
    _, P = racing
    ang = joint_angles(P)
    R = joint_matrices(segment_frames(P).T)
    ok = ~ang.missing
    for j, cols in enumerate(([0, 1, 2], [3, None, 4], [5, 6, 7])):
        ref = Rotation.from_matrix(np.swapaxes(R[ok, j], 1, 2)).as_euler("ZXY", degrees=True)
        for k, c in enumerate(cols):
            if c is None:
                continue
            d = (ang.values[ok, c] - ref[:, k] + 180) % 360 - 180
            assert np.abs(d).max() < 1e-6


def test_gaps_stay_gaps(racing, racing_c3d):
    c, P = racing
    import ezc3d
    raw = ezc3d.c3d(str(racing_c3d))["data"]["points"]
    i = c.labels.index("GloveR1")
    raw_gap = np.isnan(raw[0, i])
    assert raw_gap.sum() == 11
    assert np.array_equal(np.isnan(P[:, 6, 0]), raw_gap | np.isnan(P[:, 6, 0]))
    ang = joint_angles(P)
    any_gap = ~np.all(np.isfinite(P), axis=(1, 2))
    assert np.array_equal(ang.missing, any_gap)
    # each rotation is a gap exactly where a marker it needs is missing
    gone = ~np.all(np.isfinite(P), axis=2)                      # (F, 7)
    needs = {0: [1, 2, 3, 4, 5, 6], 3: [3, 4, 5, 6], 5: [4, 5, 6, 7]}   # shoulder, elbow, wrist columns
    for col, mk in needs.items():
        expect = gone[:, [m - 1 for m in mk]].any(axis=1)
        assert np.array_equal(np.isnan(ang.values[:, col]), expect)
    assert np.all(np.isfinite(ang.values[~any_gap]))


def test_map_errors(racing):
    c, _ = racing
    with pytest.raises(ArmcapError, match="marker 7"):
        parse_marker_map("1=a,2=b,3=c,4=d,5=e,6=f")
    with pytest.raises(InputFileError, match="not in the file.*AcromionR"):
        map_markers(c, parse_marker_map(RACING_MAP.replace("GloveR1", "GloveX")))
    with pytest.raises(ArmcapError, match="twice"):
        parse_marker_map("1=a,1=b")


def test_corrupt_c3d(tmp_path):
    p = tmp_path / "x.c3d"
    p.write_bytes(b"not a c3d at all")
    with pytest.raises(InputFileError, match="not a readable C3D"):
        read_c3d(p)
