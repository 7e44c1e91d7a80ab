"""Decoding ahead of the tracking loop: a forked decoding process or a thread
(app/core/prefetch.py) must hand over exactly the frames asked for, in order,
and report a bad frame as the reader would."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from app.core import prefetch as pf
from app.core.errors import VideoError
from app.core.video import open_video, write_video

from .conftest_video import read_stamp, stamped_frames

KINDS = [pf.ForkPrefetch, pf.ThreadPrefetch]


@pytest.fixture(scope="module")
def two_videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("pre")
    a, b = d / "a.avi", d / "b.avi"
    write_video(a, stamped_frames(60), 25, "mjpeg")
    write_video(b, stamped_frames(50), 25, "mjpeg")
    return a, b


def _grid(n1, n2, offset):
    f = np.arange(0, n1)
    own = np.array([f, f + offset])
    own[1][(own[1] < 0) | (own[1] >= n2)] = -1
    return own


@pytest.mark.parametrize("kind", KINDS)
def test_frames_arrive_exactly_and_in_order(two_videos, kind):
    srcs = [open_video(p) for p in two_videos]
    own = _grid(60, 50, 3)                               # camera 2 runs out at its frame 49
    feed = kind(srcs, own, depth=4)
    try:
        for j in range(own.shape[1]):
            for c in range(2):
                if own[c, j] < 0:
                    continue
                img = feed.get(c, int(own[c, j]))
                assert read_stamp(img) == own[c, j]
                assert not img.flags.writeable
        # the caller's own sources were left alone meanwhile
        assert read_stamp(srcs[0].frame(7)) == 7 and read_stamp(srcs[1].frame(30)) == 30
    finally:
        feed.close()
        for s in srcs:
            s.close()


@pytest.mark.parametrize("kind", KINDS)
def test_an_undecodable_frame_is_raised_where_it_is_asked_for(two_videos, tmp_path, kind):
    data = two_videos[0].read_bytes()
    bad = tmp_path / "cut.avi"
    bad.write_bytes(data[: len(data) * 2 // 3])          # the index survives in memory, the frames do not
    src = open_video(two_videos[0])
    cut = open_video(two_videos[0])
    cut.path = bad                                        # reopen() reads the truncated file
    own = np.array([np.arange(60)])
    feed = kind([cut], own)
    try:
        with pytest.raises(VideoError):
            for f in range(60):
                assert read_stamp(feed.get(0, f)) == f
    finally:
        feed.close()
        src.close()
        cut.close()


@pytest.mark.parametrize("kind", KINDS)
def test_asking_out_of_order_is_an_error_and_close_ends_the_decoder(two_videos, kind):
    srcs = [open_video(two_videos[0])]
    feed = kind(srcs, np.array([np.arange(20)]))
    try:
        with pytest.raises(RuntimeError, match="order"):
            feed.get(0, 5)
    finally:
        feed.close()
        srcs[0].close()
    if kind is pf.ForkPrefetch:
        assert feed._pid is None                          # reaped, no stray process
    else:
        assert not feed._thread.is_alive()


def test_fork_only_when_no_other_thread_runs(monkeypatch, two_videos):
    monkeypatch.delenv("ARMCAP_PREFETCH", raising=False)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not pf.fork_is_safe()
        src = open_video(two_videos[0])
        feed = pf.open_prefetch([src], np.array([np.arange(3)]))
        assert isinstance(feed, pf.ThreadPrefetch)
        feed.close()
        src.close()
    finally:
        stop.set()
        t.join()
    monkeypatch.setenv("ARMCAP_PREFETCH", "thread")
    src = open_video(two_videos[0])
    feed = pf.open_prefetch([src], np.array([np.arange(3)]))
    assert isinstance(feed, pf.ThreadPrefetch)
    feed.close()
    src.close()
