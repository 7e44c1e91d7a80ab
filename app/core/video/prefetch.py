"""Decode a take's frames ahead of the tracking loop.

The loop asks for the cameras' frames in a fixed order (the seed frames,
then sample by sample, camera by camera); :class:`ThreadPrefetch` decodes
them in that order on background threads, one per camera, while the loop
detects and tracks (PyAV releases the GIL while it decodes), so a take
costs little more than decoding it.

The prefetcher owns the sources until ``close``: the caller reads no frame
from them meanwhile.  ``get(c, n)`` returns camera c's frame n, which must be
the next in the order; a decoding error is raised there, as the reader raised
it.

(A forked decoding process was tried too: without the GIL to share it did
no better here — copying the frames out of shared memory and the child's
copy-on-write faults cost what the GIL had.)
"""
from __future__ import annotations

import queue
import threading


def frame_order(own, first=()) -> list[tuple[int, int]]:
    """``first`` (camera, frame) pairs, then the frames ``own (C, S)`` sample by
    sample, camera by camera (−1 = that camera has no frame there)."""
    C = own.shape[0]
    return [*((int(c), int(f)) for c, f in first),
            *((c, int(own[c, j])) for j in range(own.shape[1]) for c in range(C) if own[c, j] >= 0)]


#: Bytes of decoded frames each camera's queue may hold ahead of the loop (see :func:`queue_depth`).
BUDGET_BYTES = 32 * 1024 * 1024
MIN_DEPTH, MAX_DEPTH = 8, 128


def queue_depth(source) -> int:
    """Frames a camera's decoder may run ahead: BUDGET_BYTES of its frames, 8 .. 128 (640 × 480:
    109, 1280 × 1024: 25).  Ahead is where the decoders' time goes while the loop is busy with
    something else - the seeds, a re-search, a cross-check - and is then not lost: measured on the
    demo takes (2 cores, pairwise in the same run), 8 frames a camera made the take 17-25 %
    slower than 24 or more."""
    w, h = int(getattr(source, "width", 0) or 0), int(getattr(source, "height", 0) or 0)
    if w <= 0 or h <= 0:
        return MIN_DEPTH
    return int(min(MAX_DEPTH, max(MIN_DEPTH, BUDGET_BYTES // (w * h))))


def open_prefetch(sources, order, depth: int | None = None):
    """A prefetcher of the ``order`` (list of (camera, frame)) of ``sources``; ``depth``: frames
    queued per camera (default :func:`queue_depth` of each source)."""
    return ThreadPrefetch(sources, order, depth)


class ThreadPrefetch:
    """Decode on background threads, one per camera (PyAV releases the GIL while it decodes):
    each camera's frames in the order's own sequence for that camera, into its own queue.

    Measured on the demo takes (2 cores): one thread decoding both cameras was the
    bottleneck of the whole take, its frames slower than alone while the tracking ran
    beside it; two decoders overlap (two videos decode 2x faster on two threads)."""

    def __init__(self, sources, order, depth: int | None = None):
        self._order = [(int(c), int(f)) for c, f in order]
        cams = sorted({c for c, _ in self._order})
        self._qs = {c: queue.Queue(maxsize=max(1, int(depth) if depth is not None else queue_depth(sources[c])))
                    for c in cams}
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._work, args=(sources[c], c, [f for k, f in self._order if k == c]),
                                          daemon=True) for c in cams]
        for t in self._threads:
            t.start()

    @property
    def _thread(self):
        """The first decoding thread (kept for callers that look at one)."""
        return self._threads[0] if self._threads else threading.current_thread()

    def _work(self, source, c, frames):
        q = self._qs[c]
        for f in frames:
            if self._stop.is_set():
                return
            try:
                item = (c, f, source.frame(f), None)
            except Exception as err:               # handed to the reader, raised there
                item = (c, f, None, err)
            while not self._stop.is_set():
                try:
                    q.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if item[3] is not None:
                return

    def get(self, camera: int, frame: int):
        q = self._qs.get(int(camera))
        if q is None:
            raise RuntimeError(f"prefetch order broken: camera {camera + 1} is not in the order")
        c, f, img, err = q.get()
        if err is not None:
            raise err
        _check_order(camera, frame, c, f)
        return img

    def close(self):
        self._stop.set()
        for q in self._qs.values():
            while not q.empty():
                try:
                    q.get_nowait()
                except queue.Empty:
                    break
        for t in self._threads:
            t.join(timeout=2.0)


def _check_order(camera, frame, c, f):
    if (c, f) != (camera, frame):
        raise RuntimeError(f"prefetch order broken: wanted camera {camera + 1} frame {frame}, "
                           f"got camera {c + 1} frame {f}")
