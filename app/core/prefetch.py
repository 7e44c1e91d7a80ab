"""Decode a take's frames ahead of the tracking loop.

The loop asks for the cameras' frames in a fixed order (the seed frames,
then sample by sample, camera by camera); :class:`ThreadPrefetch` decodes
them in that order on a background thread while the loop detects and
tracks (PyAV releases the GIL while it decodes), so a take costs little
more than decoding it.  One thread for all cameras: the other core is the
tracking's.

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


def open_prefetch(sources, order, depth: int = 16):
    """A prefetcher of the ``order`` (list of (camera, frame)) of ``sources``."""
    return ThreadPrefetch(sources, order, depth)


class ThreadPrefetch:
    """Decode on a background thread (PyAV releases the GIL while decoding)."""

    def __init__(self, sources, order, depth: int = 16):
        self._q = queue.Queue(maxsize=depth)
        self._order = list(order)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, args=(sources,), daemon=True)
        self._thread.start()

    def _work(self, sources):
        for c, f in self._order:
            if self._stop.is_set():
                return
            try:
                item = (c, f, sources[c].frame(f), None)
            except Exception as err:               # handed to the reader, raised there
                item = (c, f, None, err)
            while not self._stop.is_set():
                try:
                    self._q.put(item, timeout=0.1)
                    break
                except queue.Full:
                    continue
            if item[3] is not None:
                return

    def get(self, camera: int, frame: int):
        c, f, img, err = self._q.get()
        if err is not None:
            raise err
        _check_order(camera, frame, c, f)
        return img

    def close(self):
        self._stop.set()
        while not self._q.empty():
            try:
                self._q.get_nowait()
            except queue.Empty:
                break
        self._thread.join(timeout=2.0)


def _check_order(camera, frame, c, f):
    if (c, f) != (camera, frame):
        raise RuntimeError(f"prefetch order broken: wanted camera {camera + 1} frame {frame}, "
                           f"got camera {c + 1} frame {f}")
