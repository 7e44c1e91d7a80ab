"""Newest-request-wins frame loading, one loader per camera.

The GUI thread calls :meth:`FrameLoader.request` with the camera's own frame
number.  A frame already in the cache around the cursor is returned at once
(stepping never waits for a decoder); otherwise the request replaces any
pending one — while the operator drags the scrubber, stale requests are
simply overwritten and never decoded — and the loader's thread decodes it
with its *own* source (``VideoSource.reopen()``: a source is used by one
thread only) and reports it through the queued :attr:`FrameLoader.frameReady`
signal.  Between requests the thread fills the cache with the frames after
the cursor (a running decoder: no seek) and a few before it, and drops that
work as soon as a new request arrives.

Optionally the thread also runs marker detection on each frame it decodes
(``set_detect``), so the "detected blobs" overlay costs the GUI nothing.
"""
from __future__ import annotations

import collections
import logging
import threading

import numpy as np
from PySide6.QtCore import QObject, QThread, Signal

log = logging.getLogger(__name__)
PREFETCH_DELAY_S = 0.012        # s; longer than painting both views, shorter than a key repeat


class _Entry:
    __slots__ = ("image", "blobs", "shift")

    def __init__(self, image, blobs=None, shift=None):
        self.image = image
        self.blobs = blobs
        self.shift = shift                       # (du, dv) reference-marker shift, None = not measured


class FrameLoader(QObject):
    """Frames of one camera for the views; see the module docstring.

    ``frameReady(own_frame, image (H, W) uint8, blobs (N, 2) px or None,
    shift (du, dv) px)``: with reference settings (``set_reference``) the
    shift of the frame's reference marker from its place (the frame grabber's
    whole-image jolt), which the views undo so that the corrected tracks sit
    on their blobs; (0, 0) otherwise.  ``failed(own_frame, message)``.
    """

    frameReady = Signal(int, object, object, object)
    failed = Signal(int, str)

    def __init__(self, source, cache_frames: int = 48, ahead: int = 8, behind: int = 3, parent=None):
        super().__init__(parent)
        self.n_frames = source.n_frames
        self.cache_frames = max(4, int(cache_frames))
        self.ahead, self.behind = int(ahead), int(behind)
        self._cache: collections.OrderedDict[int, _Entry] = collections.OrderedDict()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending: int | None = None        # newest request not yet served
        self._cursor: int | None = None         # the frame prefetching is centred on
        self._generation = 0                    # bumped by every request: prefetch checks it
        self._detect = None                     # DetectSettings or None
        self._reference = None                  # DetectSettings with use_reference, or None
        self._stop = False
        self.decoded = 0                        # frames decoded (tests, benchmarks)
        self.dropped = 0                        # requests replaced before being served
        self._thread = _LoaderThread(self, source)
        self._thread.start()

    # -- GUI thread -------------------------------------------------------------
    def request(self, own_frame: int | None):
        """Ask for a frame; returns ``(image, blobs, shift)`` at once when cached, else None
        (the frame will come through ``frameReady`` unless a newer request replaces it)."""
        if own_frame is None:
            return None
        f = int(own_frame)
        with self._lock:
            self._cursor = f
            self._generation += 1
            e = self._cache.get(f)
            if e is not None and self._complete(e):
                self._cache.move_to_end(f)
                self._pending = None
                self._wake.notify()              # prefetch around the new cursor
                return e.image, e.blobs, e.shift or (0.0, 0.0)
            if self._pending is not None and self._pending != f:
                self.dropped += 1
            self._pending = f
            self._wake.notify()
        return None

    def cached(self, own_frame: int) -> bool:
        with self._lock:
            return int(own_frame) in self._cache

    def _complete(self, e: _Entry) -> bool:
        return (self._detect is None or e.blobs is not None) and (self._reference is None or e.shift is not None)

    def set_detect(self, settings) -> None:
        """Detection settings for the blob overlay (None = no detection)."""
        with self._lock:
            self._detect = settings
            for e in self._cache.values():
                e.blobs = None

    def set_reference(self, settings) -> None:
        """Settings whose reference marker steadies the frames (None, or no
        ``use_reference``: every shift is (0, 0))."""
        ref = settings if settings is not None and getattr(settings, "use_reference", False) else None
        with self._lock:
            if ref is self._reference:
                return
            self._reference = ref
            for e in self._cache.values():
                e.shift = None

    def clear_cache(self) -> None:
        with self._lock:
            self._cache.clear()

    def close(self, wait_ms: int = 2000) -> None:
        with self._lock:
            self._stop = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.wait(wait_ms)
            if self._thread.isFinished():
                self._thread.loader = self._thread.source = None     # no reference cycle left to collect
                self._thread = None
        with self._lock:
            self._cache.clear()

    # -- loader thread ------------------------------------------------------------
    def _put(self, f: int, e: _Entry) -> None:
        self._cache[f] = e
        self._cache.move_to_end(f)
        while len(self._cache) > self.cache_frames:
            # evict the cached frame farthest from the cursor
            cur = self._cursor if self._cursor is not None else f
            far = max(self._cache, key=lambda k: abs(k - cur))
            del self._cache[far]

    def _prefetch_order(self, cur: int):
        order = [cur + k for k in range(1, self.ahead + 1)] + [cur - k for k in range(1, self.behind + 1)]
        return [f for f in order if 0 <= f < self.n_frames]


class _LoaderThread(QThread):
    def __init__(self, loader: FrameLoader, source):
        super().__init__()
        self.loader = loader
        self.source = source

    def run(self) -> None:
        ld = self.loader
        try:
            src = self.source.reopen()
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("cannot reopen %s", getattr(self.source, "path", "video"))
            ld.failed.emit(-1, str(err))
            return
        try:
            self._loop(ld, src)
        finally:
            src.close()

    def _decode(self, ld: FrameLoader, src, f: int, detect, reference=None):
        img = src.frame(f)
        ld.decoded += 1
        blobs = shift = None
        if detect is not None:
            from app.core.detect.blobs import detect as run_detect
            try:
                found = run_detect(img, detect)
                blobs = found.as_uv()
                shift = found.reference_shift
            except Exception:  # noqa: BLE001 - an overlay must not stop the loader
                log.exception("blob detection failed on frame %d", f)
                blobs = np.zeros((0, 2))
        if reference is not None and (shift is None or detect is not reference):
            from app.core.detect.blobs import reference_shift
            try:
                shift = reference_shift(img, reference)
            except Exception:  # noqa: BLE001 - steadying must not stop the loader
                log.exception("reference marker search failed on frame %d", f)
                shift = None
        ok = shift is not None and np.isfinite(shift).all()
        return _Entry(img, blobs, (float(shift[0]), float(shift[1])) if ok else (0.0, 0.0))

    def _loop(self, ld: FrameLoader, src) -> None:
        while True:
            with ld._lock:
                while not ld._stop and ld._pending is None and not self._prefetch_due(ld):
                    ld._wake.wait()
                if ld._stop:
                    return
                f = ld._pending
                ld._pending = None
                detect = ld._detect
                reference = ld._reference
                gen = ld._generation
                cursor = ld._cursor
            if f is not None:
                try:
                    e = self._decode(ld, src, f, detect, reference)
                except Exception as err:  # noqa: BLE001
                    log.warning("frame %d of %s: %s", f, getattr(src, "path", "?"), err)
                    ld.failed.emit(f, str(err))
                    continue
                with ld._lock:
                    ld._put(f, e)
                    newest = ld._pending is None
                if newest:                      # a newer request makes this one stale: not shown
                    ld.frameReady.emit(f, e.image, e.blobs, e.shift or (0.0, 0.0))
                    with ld._lock:              # let the GUI thread show it before prefetching competes for the GIL
                        if ld._pending is None and not ld._stop:
                            ld._wake.wait(PREFETCH_DELAY_S)
                continue
            # prefetch around the cursor until a new request comes
            for g in ld._prefetch_order(cursor):
                with ld._lock:
                    if ld._stop or ld._pending is not None or ld._generation != gen:
                        break
                    have = g in ld._cache and ld._complete(ld._cache[g])
                if have:
                    continue
                try:
                    e = self._decode(ld, src, g, detect, reference)
                except Exception:  # noqa: BLE001 - a bad frame is reported when it is asked for
                    continue
                with ld._lock:
                    ld._put(g, e)
            with ld._lock:
                self._done_gen = gen

    _done_gen = -1

    def _prefetch_due(self, ld: FrameLoader) -> bool:
        return ld._cursor is not None and ld._generation != self._done_gen
