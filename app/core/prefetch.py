"""Decode a take's frames ahead of the tracking loop, off its core.

The loop asks for the cameras' frames in a fixed order (sample by sample,
camera by camera); a prefetcher decodes them in that order while the loop
detects and tracks, so a take costs little more than decoding it.

* :class:`ForkPrefetch` (Linux, single-threaded caller): a forked child
  process decodes into a ring of shared-memory slots.  Decoding in a thread
  of the same process shares the GIL: PyAV hands it back and forth several
  times a frame, and measured here that made the tracking loop's own work
  1.8× slower — in a process of its own the decoder takes nothing from it.
* :class:`ThreadPrefetch`: the same on a background thread, wherever a fork
  is not safe (other threads running — the workbench — or no ``fork``).

Both decode from fresh instances of the sources (``reopen``), so the caller
may go on reading its own meanwhile.  ``get(c, n)`` returns camera c's frame
n, which must be the next in the order; a decoding error is raised there, naming the camera's video and frame.
``open_prefetch`` picks one (``ARMCAP_PREFETCH=thread|fork`` overrides).
"""
from __future__ import annotations

import mmap
import os
import queue
import signal
import struct
import sys
import threading

import numpy as np

from app.core.errors import VideoError

_MSG = struct.Struct("<iiii")          # sequence number, camera, frame, length of an error message (0 = ok)


def _order(n_cameras: int, own) -> list[tuple[int, int]]:
    return [(c, int(own[c, j])) for j in range(own.shape[1]) for c in range(n_cameras) if own[c, j] >= 0]


def open_prefetch(sources, own, depth: int = 16):
    """A prefetcher for the frames ``own (C, S)`` (−1 = none) of ``sources``."""
    mode = os.environ.get("ARMCAP_PREFETCH", "auto")
    if mode == "fork" or (mode == "auto" and fork_is_safe()):
        return ForkPrefetch(sources, own, depth)
    return ThreadPrefetch(sources, own, depth)


def fork_is_safe() -> bool:
    """A fork copies only the calling thread: safe when it is the only one (and on Linux,
    where a forked child may go on using the libraries it inherited)."""
    return sys.platform.startswith("linux") and hasattr(os, "fork") and threading.active_count() == 1


class ThreadPrefetch:
    """Decode on a background thread (PyAV releases the GIL while decoding)."""

    def __init__(self, sources, own, depth: int = 16):
        self._q = queue.Queue(maxsize=depth)
        self._order = _order(len(sources), own)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, args=(sources,), daemon=True)
        self._thread.start()

    def _work(self, sources):
        own = {}
        for c, f in self._order:
            if self._stop.is_set():
                return
            try:
                if c not in own:
                    own[c] = _own_source(sources[c])
                item = (c, f, own[c].frame(f), None)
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


class ForkPrefetch:
    """Decode in a forked child process into ``depth`` shared-memory slots.

    Two pipes carry the hand-over: the child waits for a free-slot token,
    decodes the next frame into that slot and announces it; the parent
    copies the frame out and returns the token.  Blocking pipe reads release
    the GIL; the child never runs the parent's clean-up (it leaves with
    ``os._exit``), and ``close`` ends it at once."""

    def __init__(self, sources, own, depth: int = 16):
        self._order = _order(len(sources), own)
        self._shapes = [(int(s.height), int(s.width)) for s in sources]
        self._slot = max(h * w for h, w in self._shapes)
        self._depth = depth
        self._mm = mmap.mmap(-1, max(1, depth * self._slot))
        self._next = 0
        self._pid = None
        r_ready, w_ready = os.pipe()
        r_free, w_free = os.pipe()
        pid = os.fork()
        if pid == 0:                                     # the child: decode, announce, repeat
            code = 0
            try:
                os.close(r_ready)
                os.close(w_free)
                self._child(sources, w_ready, r_free)
            except BaseException:                        # pragma: no cover - reported through the pipe
                code = 1
            finally:
                os._exit(code)
        self._pid = pid
        os.close(w_ready)
        os.close(r_free)
        self._ready, self._free = r_ready, w_free
        os.write(self._free, b"x" * min(depth, max(1, len(self._order))))

    def _child(self, sources, w_ready, r_free):
        view = np.frombuffer(self._mm, np.uint8)
        own = {}
        for k, (c, f) in enumerate(self._order):
            if os.read(r_free, 1) != b"x":               # the parent has gone or closed
                return
            try:
                if c not in own:      # the inherited source shares its file offsets with the parent's
                    own[c] = _own_source(sources[c])
                img = own[c].frame(f)
            except Exception as err:
                why = (str(err) or type(err).__name__).encode("utf-8", "replace")
                _write_all(w_ready, _MSG.pack(k, c, f, len(why)) + why)
                return
            s = (k % self._depth) * self._slot
            view[s:s + img.size] = img.reshape(-1)
            _write_all(w_ready, _MSG.pack(k, c, f, 0))

    def get(self, camera: int, frame: int):
        k, c, f, n_err = _MSG.unpack(_read_exactly(self._ready, _MSG.size))
        if n_err:
            raise VideoError(_read_exactly(self._ready, n_err).decode("utf-8", "replace"))
        if k != self._next:
            raise RuntimeError(f"prefetch order broken: frame number {k} in the ring, {self._next} expected")
        _check_order(camera, frame, c, f)
        h, w = self._shapes[c]
        s = (k % self._depth) * self._slot
        img = np.frombuffer(self._mm, np.uint8, h * w, s).reshape(h, w).copy()
        img.flags.writeable = False
        self._next += 1
        if self._next + self._depth - 1 < len(self._order):
            os.write(self._free, b"x")                   # the slot is free again
        return img

    def close(self):
        if self._pid is None:
            return
        for fd in (self._free, self._ready):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            os.kill(self._pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        try:
            os.waitpid(self._pid, 0)
        except ChildProcessError:                        # already reaped elsewhere
            pass
        self._pid = None
        self._mm.close()

    def __del__(self):                                   # a prefetcher left open: no stray child
        try:
            self.close()
        except Exception:
            pass


def _own_source(source):
    """A fresh instance of ``source`` for the prefetcher (the caller goes on using its own)."""
    return source.reopen() if hasattr(source, "reopen") else source


def _check_order(camera, frame, c, f):
    if (c, f) != (camera, frame):
        raise RuntimeError(f"prefetch order broken: wanted camera {camera + 1} frame {frame}, "
                           f"got camera {c + 1} frame {f}")


def _read_exactly(fd: int, n: int) -> bytes:
    out = b""
    while len(out) < n:
        chunk = os.read(fd, n - len(out))
        if not chunk:
            raise VideoError("the decoding process ended unexpectedly")
        out += chunk
    return out


def _write_all(fd: int, data: bytes) -> None:
    while data:
        data = data[os.write(fd, data):]
