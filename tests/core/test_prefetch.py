"""Decoding ahead of the tracking loop (app/core/video/prefetch.py): the frames
asked for, exactly and in order, and a bad frame reported as the reader would."""
from __future__ import annotations

import numpy as np
import pytest

from app.core.errors import VideoError
from app.core.video import prefetch as pf
from app.core.video.source import open_video
from app.core.video.writer import write_video

from .conftest_video import read_stamp, stamped_frames


@pytest.fixture(scope="module")
def two_videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("pre")
    a, b = d / "a.avi", d / "b.avi"
    write_video(a, stamped_frames(60), 25, "mjpeg")
    write_video(b, stamped_frames(50), 25, "mjpeg")
    return a, b


def test_the_order_is_the_seeds_then_sample_by_sample_camera_by_camera():
    own = np.array([[4, 5, 6], [7, -1, 9]])
    assert pf.frame_order(own, first=[(0, 0), (0, 1), (1, 3)]) == [
        (0, 0), (0, 1), (1, 3), (0, 4), (1, 7), (0, 5), (0, 6), (1, 9)]


def test_frames_arrive_exactly_and_in_order(two_videos):
    srcs = [open_video(p) for p in two_videos]
    f = np.arange(2, 60)
    own = np.array([f, f + 3])
    own[1][own[1] >= 50] = -1                        # camera 2 runs out at its frame 49
    order = pf.frame_order(own, first=[(0, 0), (0, 1), (1, 3), (1, 4)])
    feed = pf.open_prefetch(srcs, order, depth=4)
    try:
        for c, n in order:
            img = feed.get(c, n)
            assert read_stamp(img) == n
            assert not img.flags.writeable
    finally:
        feed.close()
        for s in srcs:
            s.close()


def test_an_undecodable_frame_is_raised_where_it_is_asked_for(two_videos, tmp_path):
    data = two_videos[0].read_bytes()
    bad = tmp_path / "cut.avi"
    bad.write_bytes(data[: len(data) * 2 // 3])
    src = open_video(two_videos[0]).reopen()
    cut = type(src)(bad, _index=(src._pts, src._key, src._synthetic, src._tick_s))  # the index outlives the cut
    feed = pf.open_prefetch([cut], [(0, f) for f in range(60)])
    try:
        with pytest.raises(VideoError, match="frame"):
            for f in range(60):
                assert read_stamp(feed.get(0, f)) == f
    finally:
        feed.close()
        src.close()
        cut.close()


def test_asking_out_of_order_is_an_error_and_close_ends_the_thread(two_videos):
    src = open_video(two_videos[0])
    feed = pf.open_prefetch([src], [(0, f) for f in range(40)], depth=2)
    try:
        with pytest.raises(RuntimeError, match="order"):
            feed.get(0, 5)
    finally:
        feed.close()
        src.close()
    assert not any(t.is_alive() for t in feed._threads)   # not left blocked on a full queue


def test_each_camera_decodes_ahead_by_its_byte_budget():
    """32 MiB of frames a camera, 8 .. 128: the decoders keep running while the loop is busy."""
    class Size:
        def __init__(self, w, h):
            self.width, self.height = w, h
    assert pf.queue_depth(Size(640, 480)) == 32 * 1024 * 1024 // (640 * 480) == 109
    assert pf.queue_depth(Size(1280, 1024)) == 25
    assert pf.queue_depth(Size(3840, 2160)) == pf.MIN_DEPTH == 8
    assert pf.queue_depth(Size(160, 120)) == pf.MAX_DEPTH == 128
    assert pf.queue_depth(object()) == pf.MIN_DEPTH


def test_the_decoders_fill_their_queues_before_the_loop_asks(two_videos):
    import time
    srcs = [open_video(p) for p in two_videos]
    order = pf.frame_order(np.array([np.arange(40), np.arange(40)]))
    feed = pf.open_prefetch(srcs, order)
    try:
        want = {c: min(pf.queue_depth(srcs[c]), 40) for c in (0, 1)}
        t0 = time.monotonic()
        while any(feed._qs[c].qsize() < want[c] for c in (0, 1)) and time.monotonic() - t0 < 20:
            time.sleep(0.01)
        assert {c: feed._qs[c].qsize() for c in (0, 1)} == want
        for c, n in order:
            assert read_stamp(feed.get(c, n)) == n
    finally:
        feed.close()
        for s in srcs:
            s.close()
