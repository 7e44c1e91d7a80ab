"""The motion energy's values, and the frames the motion score decodes read again by the processing."""
from __future__ import annotations

import numpy as np
import pytest

from app.core.pipeline import camera_tracks as ct
from app.core.video.motion import motion_energies
from app.core.video.source import open_video
from app.core.video.writer import write_video


def _scene(n=12, h=96, w=128):
    """Dark frames with two bright spots moving 4 px a frame to the right: grey uint8."""
    out = []
    for i in range(n):
        img = np.full((h, w), 20, np.uint8)
        img[30:38, 10 + 4 * i:18 + 4 * i] = 220
        img[60:66, 90 - 2 * i:96 - 2 * i] = 200
        out.append(img)
    return out


def test_energy_of_a_uniform_change_is_that_change():
    # every pixel brighter by 3 grey levels each frame: 3 over one frame, 6 over two, 12 over four
    frames = [np.full((40, 60), 10 + 3 * i, np.uint8) for i in range(9)]
    e = motion_energies(frames, steps=(1, 2, 4), compensate_shifts=False)
    assert np.isnan(e[1][0]) and np.isnan(e[2][1]) and np.isnan(e[4][3])
    assert e[1][1:].tolist() == [3.0] * 8
    assert e[2][2:].tolist() == [6.0] * 7
    assert e[4][4:].tolist() == [12.0] * 5


def test_energy_is_the_exact_mean_absolute_difference():
    rng = np.random.default_rng(3)
    frames = [rng.integers(0, 256, (48, 64), dtype=np.uint8) for _ in range(5)]
    e = motion_energies(frames, steps=(1, 2), downsample=1, compensate_shifts=False)
    for s in (1, 2):
        for j in range(s, 5):
            want = np.abs(frames[j].astype(int) - frames[j - s].astype(int)).sum() / frames[j].size
            assert e[s][j] == want


def test_a_whole_image_shift_is_not_motion():
    # the frame grabber moves the whole image 4 px right at frame 5: no subject motion there
    base = _scene(1)[0]
    frames = [base.copy() for _ in range(5)] + [np.roll(base, 4, axis=1) for _ in range(5)]
    raw = motion_energies(frames, steps=(1,), compensate_shifts=False)[1]
    comp = motion_energies(frames, steps=(1,))[1]
    assert raw[5] > 1.5                              # the spots' edges change
    assert comp[5] < raw[5] / 10                     # moved back by the measured shift: nearly nothing
    np.testing.assert_array_equal(comp[1:5], 0.0)


@pytest.fixture
def video(tmp_path):
    path = tmp_path / "spots.avi"
    write_video(path, _scene(), 25.0, codec="mjpeg")
    ct.forget_tracks()
    yield path
    ct.forget_tracks()


def test_frames_the_motion_score_decodes_are_read_by_the_processing(video):
    with open_video(video) as src:
        fresh = [np.array(src.frame(i)) for i in range(len(src))]
        want = motion_energies(fresh, steps=(1, 2, 4))
    with open_video(video) as src:
        shared = ct.SharedFrames(src, video)
        got = motion_energies(shared, steps=(1, 2, 4))
        seen = [shared.frame(i) for i in range(len(src))]
    for s in want:                                   # the same energies through the store
        np.testing.assert_array_equal(got[s], want[s])
    assert ct.kept_bytes() == sum(im.nbytes for im in fresh)

    decoded = []
    with ct.with_kept_frames(open_video(video), video) as reader:
        real = reader._src.frame

        def counting(i):
            decoded.append(i)
            return real(i)
        reader._src.frame = counting
        again = [reader.frame(i) for i in range(len(reader))]
    assert decoded == []                             # none decoded a second time
    assert all(a is b for a, b in zip(again, seen))
    for a, b in zip(again, fresh):
        np.testing.assert_array_equal(a, b)
    assert ct.kept_bytes() == 0                      # the processing's reader forgets them on closing


def test_frames_beyond_the_budget_are_decoded_not_kept(video, monkeypatch):
    one = _scene(1)[0].nbytes
    monkeypatch.setattr(ct, "FRAMES_BUDGET_BYTES", 5 * one)
    with open_video(video) as src:
        shared = ct.SharedFrames(src, video)
        motion_energies(shared, steps=(1,))
        assert len(src) == 12
    assert ct.kept_bytes() == 5 * one
    with ct.with_kept_frames(open_video(video), video) as reader, open_video(video) as plain:
        for i in range(len(plain)):                  # the kept ones and the decoded rest: the video's frames
            np.testing.assert_array_equal(reader.frame(i), plain.frame(i))
