"""Frame-exact video: frames by 0-based number, indexed by presentation timestamp.

Frame numbers are the product's ground truth (frame 412 of both cameras makes
the 3-D point of frame 412), so nothing here trusts container metadata or
OpenCV's approximate seeking.  On open, :class:`PyAVSource` demuxes every
packet and sorts their presentation timestamps (pts, in ``time_base`` ticks;
B-frames make decode order differ); frame ``i`` is the ``i``-th pts of that
list.  A jump seeks to the keyframe at or before the frame and decodes forward
until the decoded pts equals the indexed one; a step of +1 continues the
running decoder (no seek) and a step of -1 is served from a small LRU cache of
frames around the cursor.  A folder of PNG/TIFF/JPEG images is a source with
the same interface (:class:`ImageSequenceSource`).

Frames are grey ``(H, W)`` uint8 arrays (luma, full 0..255 range), read-only
because the cache shares them; copy one to draw on it.  Times are seconds.

Threads: one source is used by one thread.  A second thread (a GUI prefetcher,
a tracker) opens its own instance, cheaply with :meth:`VideoSource.reopen`.
"""
from __future__ import annotations

import bisect
import collections
import contextlib
import fractions
import itertools
import operator
import re
import threading
from pathlib import Path

import av
import av.logging
import cv2
import numpy as np

from app.core.errors import VideoError

IMAGE_SUFFIXES = {".png": "png", ".tif": "tiff", ".tiff": "tiff", ".jpg": "jpeg", ".jpeg": "jpeg"}

_FULL_RANGE_8BIT = {"gray", "yuvj420p", "yuvj422p", "yuvj444p", "yuvj440p"}
_PLANAR_8BIT = {"yuv420p", "yuv422p", "yuv444p", "yuv440p", "nv12", "nv21"}


class FrameIndexError(VideoError, IndexError):
    """A frame number outside ``0 .. n_frames - 1``."""


GAP_FACTOR = 1.5  # a pts step above 1.5 nominal frame durations means dropped frames


def timing_findings(pts, fps: float, tick_s: float) -> dict:
    """Timing problems of presentation timestamps ``pts`` (ints, ticks of ``tick_s`` s).

    ``fps`` is the nominal rate.  Returns 0-based frame numbers:
    ``duplicated``: frames whose pts equals the previous frame's;
    ``dropped``: ``{"after_frame": n, "missing": k}`` where the step after frame
    ``n`` exceeds ``GAP_FACTOR`` nominal durations (``k`` = whole frames lost);
    ``vfr``: True when frame number is not time × fps, i.e. some step differs
    from the nominal duration by more than 1 tick or 1 % (so a dropped or
    duplicated frame also makes it True).
    """
    d = np.diff(np.asarray(pts, dtype=np.int64))
    if fps > 0 and tick_s > 0:
        nominal = 1.0 / (fps * tick_s)
    else:
        nominal = float(np.median(d[d > 0])) if np.any(d > 0) else 1.0
    tol = min(max(1.0, 0.01 * nominal), 0.25 * nominal)
    gaps = np.flatnonzero(d > GAP_FACTOR * nominal)
    return {
        "vfr": bool(np.any(np.abs(d - nominal) > tol)),
        "duplicated": (np.flatnonzero(d == 0) + 1).tolist(),
        "dropped": [{"after_frame": int(i), "missing": max(1, int(round(d[i] / nominal)) - 1)} for i in gaps],
    }


def natural_key(name: str):
    """Sort key putting ``img2`` before ``img10``."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t.lower()) for t in re.split(r"(\d+)", name) if t]


_log_lock = threading.Lock()
_log_state = {"users": 0, "saved": None}


@contextlib.contextmanager
def _ffmpeg_errors():
    """Capture FFmpeg's log lines of this thread; yields the live list of ``(level, name, text)``."""
    with _log_lock:
        if _log_state["users"] == 0:
            _log_state["saved"] = av.logging.get_level(), av.logging.get_skip_repeated()
            if _log_state["saved"][0] is None:  # PyAV keeps FFmpeg's log off by default
                av.logging.set_level(av.logging.ERROR)
            av.logging.set_skip_repeated(False)  # the same reason may be due again
        _log_state["users"] += 1
    try:
        with av.logging.Capture() as logs:
            yield logs
    finally:
        with _log_lock:
            _log_state["users"] -= 1
            if _log_state["users"] == 0:
                av.logging.set_level(_log_state["saved"][0])
                av.logging.set_skip_repeated(_log_state["saved"][1])


def _reason(err: Exception, logs=()) -> str:
    """The decoder's reason: FFmpeg's error text plus its logged error lines."""
    text = getattr(err, "strerror", None) or str(err)
    lines = [m.strip() for lvl, _, m in logs if lvl <= av.logging.ERROR and m.strip()]
    detail = "; ".join(dict.fromkeys(lines))
    return f"{text} ({detail})" if detail else text


class VideoSource:
    """Frames by 0-based number; subclasses implement ``_load(index)``.

    Attributes: ``path``, ``n_frames``, ``fps`` (nominal, frames/s), ``width``,
    ``height`` (pixels), ``codec`` (e.g. ``"h264"``, ``"png"``), ``kind``
    (``"video"`` or ``"images"``).
    """

    kind = "video"

    def __init__(self, path, cache_size: int = 32):
        self.path = Path(path)
        self.cache_size = max(2, int(cache_size))
        self._cache: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        self.n_frames, self.fps, self.width, self.height, self.codec = 0, 0.0, 0, 0, ""
        self._pts: list[int] = []
        self._tick_s = 1.0

    def __len__(self) -> int:
        return self.n_frames

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.path} {self.n_frames} frames {self.width}x{self.height} {self.fps:g} fps>"

    def close(self) -> None:
        self._cache.clear()

    def reopen(self) -> "VideoSource":  # pragma: no cover - subclasses
        """A fresh, independent instance of the same source (for another thread)."""
        raise NotImplementedError

    def _check(self, index) -> int:
        i = operator.index(index)  # ints and numpy integers; a float is a programming error
        if not 0 <= i < self.n_frames:
            raise FrameIndexError(f"{self.path}: frame {i} is outside 0..{self.n_frames - 1}")
        return i

    def frame(self, index: int) -> np.ndarray:
        """Frame ``index`` (0-based) as a read-only grey ``(H, W)`` uint8 array."""
        i = self._check(index)
        img = self._cache.get(i)
        if img is None:
            img = self._load(i)
        self._cache_put(i, img)
        return img

    def _cache_put(self, i: int, img: np.ndarray) -> None:
        self._cache[i] = img
        self._cache.move_to_end(i)
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)

    def _load(self, i: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def time_s(self, index) -> float:
        """Presentation time of frame ``index`` in seconds after the first frame."""
        i = self._check(index)
        return float((self._pts[i] - self._pts[0]) * self._tick_s)

    def times_s(self) -> np.ndarray:
        """Presentation times of all frames, ``(n_frames,)`` float seconds."""
        return (np.asarray(self._pts, dtype=np.float64) - self._pts[0]) * float(self._tick_s)

    def findings(self) -> dict:
        """``{"vfr": bool, "duplicated": [n, ...], "dropped": [{"after_frame": n, "missing": k}]}``."""
        return timing_findings(self._pts, self.fps, float(self._tick_s))

    def scan(self, progress=None, should_stop=None) -> list[int]:
        """Decode every frame in order; return the numbers of undecodable frames.

        ``progress(done, total)`` is called now and then; ``should_stop()`` ends early.
        """
        bad = []
        for i in range(self.n_frames):
            if should_stop is not None and should_stop():
                break
            try:
                self.frame(i)
            except VideoError:
                bad.append(i)
            if progress is not None and (i % 50 == 0 or i == self.n_frames - 1):
                progress(i + 1, self.n_frames)
        return bad


def _grey(f: av.VideoFrame) -> np.ndarray:
    """Luma of a decoded frame as a full-range ``(H, W)`` uint8 array."""
    fmt = f.format.name
    if fmt in _FULL_RANGE_8BIT or (fmt in _PLANAR_8BIT and int(f.color_range) == 2):
        plane = f.planes[0]
        img = np.frombuffer(plane, np.uint8).reshape(-1, plane.line_size)[: f.height, : f.width].copy()
    else:  # limited-range or non-YUV formats: let swscale convert
        img = f.to_ndarray(format="gray")
    img.flags.writeable = False
    return img


class PyAVSource(VideoSource):
    """A video file decoded with PyAV (FFmpeg), frames indexed by pts on open."""

    def __init__(self, path, cache_size: int = 32, *, _index=None):
        super().__init__(path, cache_size)
        self._errors: dict[int, str] = {}  # pts -> decoder's reason, for undecodable packets
        self._pos: int | None = None  # number of the frame the running decoder gave last
        self._iter = iter(())
        self._shape_known = False
        with _ffmpeg_errors() as lines:
            try:
                self._container = av.open(str(self.path))
            except (av.FFmpegError, OSError) as err:
                why = _reason(err, lines)
                if "moov atom" in why or (isinstance(err, EOFError) and self.path.suffix.lower() in {".mp4", ".mov"}):
                    why += "; if this is an MP4/MOV recording cut short, its index (moov atom, written last) is missing"
                raise VideoError(f"{self.path}: cannot open as a video: {why}") from err
        try:
            streams = self._container.streams.video
            if not streams:
                raise VideoError(f"{self.path}: the file has no video stream")
            self._stream = s = streams[0]
            self._tick_s = s.time_base or fractions.Fraction(1, 1)
            self.codec = s.codec_context.name
            self.width, self.height = s.codec_context.width, s.codec_context.height
            self.metadata_frames = int(s.frames or 0)
            self._pts, self._key, self._synthetic = _index[:3] if _index else self._build_index()
            self._tick_s = _index[3] if _index else self._tick_s
            self.n_frames = len(self._pts)
            self._keys = [0] + [i for i, k in enumerate(self._key) if k and i]  # keyframe numbers
            if self.n_frames == 0:
                raise VideoError(f"{self.path}: the video stream has no frames")
            self.fps = self._nominal_fps()
            self.height, self.width = self.frame(0).shape
            self._shape_known = True
        except BaseException:
            self._container.close()
            raise

    def reopen(self) -> "PyAVSource":
        return PyAVSource(self.path, self.cache_size, _index=(self._pts, self._key, self._synthetic, self._tick_s))

    def close(self) -> None:
        super().close()
        self._iter = iter(())
        self._container.close()

    def _build_index(self):
        """Sorted pts of every packet, their keyframe flags, and whether pts were made up."""
        pts, key, corrupt = [], [], False
        with _ffmpeg_errors() as lines:
            try:
                for p in self._container.demux(self._stream):
                    if p.size and not p.is_discard:  # discard: before an edit list's start
                        pts.append(p.pts)
                        key.append(p.is_keyframe)
                        corrupt = p.is_corrupt
            except av.FFmpegError as err:
                raise VideoError(
                    f"{self.path}: reading packets failed after frame {len(pts) - 1}: {_reason(err, lines)}"
                ) from err
        if corrupt:
            raise VideoError(f"{self.path}: the file is truncated: frame {len(pts) - 1} "
                             f"(the last of {len(pts)}) is incomplete")
        if None not in pts:
            order = sorted(range(len(pts)), key=pts.__getitem__)
            return [pts[i] for i in order], [key[i] for i in order], False
        return self._index_by_decoding()

    def _index_by_decoding(self):
        """Packets without pts: decode everything; frames are then counted, not timed."""
        self._rewind()
        pts, key, synthetic = [], [], False
        for f in self._decoded():
            synthetic = synthetic or f.pts is None
            pts.append(f.pts)
            key.append(bool(f.key_frame))
        if synthetic:  # no usable timestamps: number the frames, time them by the nominal rate
            rate = self._stream.average_rate or self._stream.guessed_rate or 25
            self._tick_s = 1 / fractions.Fraction(rate)
            pts = list(range(len(key)))
        self._pos = None
        return pts, key, synthetic

    def _rewind(self) -> None:
        """Back to the first packet; raw streams that cannot seek are opened afresh."""
        try:
            self._container.seek(0)
        except av.FFmpegError:
            self._container.close()
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]

    def _nominal_fps(self) -> float:
        """The container's rate if the timestamps agree with it, else the median frame step's."""
        if self._synthetic:
            return float(1 / self._tick_s)
        d = np.diff(self._pts)
        step = float(np.median(d[d > 0])) if np.any(d > 0) else None
        for rate in (self._stream.base_rate, self._stream.guessed_rate, self._stream.average_rate):
            if rate and (step is None or abs(1 / (rate * self._tick_s) - step) <= min(max(1.0, 0.02 * step), 0.25 * step)):
                return float(rate)
        return 1.0 / (step * float(self._tick_s)) if step else 0.0

    def _decoded(self):
        """Decoded frames from the current demuxer position; undecodable packets are noted and skipped."""
        demux = self._container.demux(self._stream)
        while True:
            try:
                packet = next(demux)
            except StopIteration:
                return
            except av.FFmpegError as err:
                self._errors.setdefault(-1, _reason(err))
                return
            try:
                frames = packet.decode()
            except av.FFmpegError as err:
                if packet.pts is not None:
                    self._errors[packet.pts] = _reason(err)
                continue
            yield from frames

    def _number(self, f) -> int | None:
        """Frame number of decoded frame ``f``, or None if it is not in the index."""
        if self._synthetic or f.pts is None:  # counted, not timed (None right after a seek)
            return (0 if self._synthetic else None) if self._pos is None else self._pos + 1
        j = -1 if self._pos is None else self._pos + 1
        if j < 0 or j >= self.n_frames or self._pts[j] != f.pts:
            j = bisect.bisect_left(self._pts, f.pts)  # after a seek, or frames were skipped
        if j >= self.n_frames or self._pts[j] != f.pts or (self._pos is not None and j <= self._pos):
            return None
        return j

    def _keyframe_at_or_before(self, i: int) -> int:
        return self._keys[bisect.bisect_right(self._keys, i) - 1]

    def _load(self, i: int) -> np.ndarray:
        pos = self._pos
        if pos is not None and pos < i and (self._synthetic or i - pos <= 8 or self._keyframe_at_or_before(i) <= pos):
            # continue the running decoder: no seek
            return self._decode_to(i, keep_from=max(pos + 1, i - self.cache_size // 2))
        backward = pos is not None and i < pos
        keep_from = i - (self.cache_size - 1 if backward else self.cache_size // 2)
        self._seek(i)
        return self._decode_to(i, keep_from)

    def _seek(self, i: int) -> None:
        """Position the decoder so that its next frames lead up to frame ``i``."""
        k = self._keyframe_at_or_before(i)
        for attempt in range(4):
            if self._synthetic or attempt == 3:
                self._rewind()  # no timestamps, or the last resort: decode from the start
            else:
                ts = self._pts[k] - (1 if k > 0 and self._pts[k - 1] == self._pts[k] else 0)
                self._container.seek(ts, stream=self._stream, backward=True, any_frame=False)
            self._pos = None
            self._errors.pop(-1, None)
            gen = self._decoded()
            for f in gen:
                j = self._number(f)
                if j is not None:
                    break
            else:
                j = None
            if j is not None and j <= i:
                self._iter = itertools.chain((f,), gen)
                return
            if self._pts[i] in self._errors:
                raise VideoError(f"{self.path}: frame {i} cannot be decoded: {self._errors[self._pts[i]]}")
            if self._synthetic:
                break
            k = self._keyframe_at_or_before(max(k - 1, 0))  # landed too late: try an earlier keyframe
        raise VideoError(f"{self.path}: cannot seek to frame {i}: the decoder gave no frame at or before it")

    def _decode_to(self, i: int, keep_from: int) -> np.ndarray:
        for f in self._iter:
            j = self._number(f)
            if j is None:
                continue
            self._pos = j
            if j >= keep_from:
                img = _grey(f)
                if self._shape_known and img.shape != (self.height, self.width):
                    raise VideoError(f"{self.path}: frame {j} is {img.shape[1]}x{img.shape[0]}, "
                                     f"the video is {self.width}x{self.height}")
                if j == i:
                    return img
                self._cache_put(j, img)
            if j > i:
                break
        else:
            self._pos = None
            self._iter = iter(())
        why = self._errors.get(self._pts[i]) or self._errors.get(-1) or "the decoder produced no picture for it"
        raise VideoError(f"{self.path}: frame {i} cannot be decoded: {why}")


class ImageSequenceSource(VideoSource):
    """A folder of PNG/TIFF/JPEG images in natural file-name order, one frame each.

    If every name ends in a number, those numbers are the timestamps (so a
    missing ``img_0042.png`` shows as a dropped frame); ``fps`` is nominal.
    """

    kind = "images"

    def __init__(self, path, cache_size: int = 32, fps: float = 25.0):
        super().__init__(path, cache_size)
        self.files = sorted((p for p in self.path.iterdir() if p.is_file() and not p.name.startswith(".")
                             and p.suffix.lower() in IMAGE_SUFFIXES), key=lambda p: natural_key(p.name))
        if not self.files:
            raise VideoError(f"{self.path}: the folder holds no PNG, TIFF or JPEG images")
        self.n_frames, self.fps, self._tick_s = len(self.files), float(fps), 1.0 / float(fps)
        kinds = {IMAGE_SUFFIXES[p.suffix.lower()] for p in self.files}
        self.codec = kinds.pop() if len(kinds) == 1 else "mixed"
        numbers = [re.search(r"(\d+)$", p.stem) for p in self.files]
        pts = [int(m.group(1)) for m in numbers] if all(numbers) else []
        self._pts = pts if pts and all(a <= b for a, b in zip(pts, pts[1:])) else list(range(self.n_frames))
        self.height, self.width = self.frame(0).shape

    def reopen(self) -> "ImageSequenceSource":
        return ImageSequenceSource(self.path, self.cache_size, self.fps)

    def _load(self, i: int) -> np.ndarray:
        f = self.files[i]
        try:
            img = cv2.imdecode(np.fromfile(f, np.uint8), cv2.IMREAD_GRAYSCALE)
        except (OSError, cv2.error) as err:
            raise VideoError(f"{self.path}: frame {i} ({f.name}) cannot be read: {err}") from err
        if img is None:
            raise VideoError(f"{self.path}: frame {i} ({f.name}) is not a readable image")
        if self.width and img.shape != (self.height, self.width):
            raise VideoError(f"{self.path}: frame {i} ({f.name}) is {img.shape[1]}x{img.shape[0]}, "
                             f"the first image is {self.width}x{self.height}")
        img.flags.writeable = False
        return img


def open_video(path, cache_size: int = 32, fps: float | None = None) -> VideoSource:
    """Open a video file or an image-sequence folder; raise VideoError if unusable.

    ``fps`` only applies to image folders (default 25 frames/s).
    """
    p = Path(path)
    if p.is_dir():
        return ImageSequenceSource(p, cache_size, fps or 25.0)
    if not p.exists():
        raise VideoError(f"{p}: no such file or folder")
    if p.stat().st_size == 0:
        raise VideoError(f"{p}: cannot open as a video: the file is empty (0 bytes)")
    not_video = not_a_video(p)
    if not_video:
        raise VideoError(f"{p}: not a video: {not_video}")
    return PyAVSource(p, cache_size)


#: The first bytes of still-image files (a picture is one frame, never a take).
IMAGE_MAGIC = {b"\x89PNG\r\n\x1a\n": "PNG", b"\xff\xd8\xff": "JPEG", b"II*\x00": "TIFF", b"MM\x00*": "TIFF",
               b"BM": "BMP"}


def not_a_video(path) -> str:
    """Why the file at ``path`` is no video, by its first bytes: a still image (one picture) or a
    text file; "" when it may be one (the decoder then decides)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return ""
    for magic, kind in IMAGE_MAGIC.items():
        if head.startswith(magic) and not (kind == "BMP" and len(head) < 26):
            return (f"it is a {kind} image (one picture, whatever its name says); give the camera's video file, or "
                    "a folder of its frames as images")
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError as err:
        text = head[:err.start].decode("utf-8") if err.start > len(head) - 4 else None
    if text and all(ch.isprintable() or ch in "\r\n\t" for ch in text):
        return "it is a text file (whatever its name says); give the camera's video file"
    return ""
