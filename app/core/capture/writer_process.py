"""One camera's writer: a process of its own that encodes the camera's frames into its video file and
time-stamp side file, so that encoding (FFV1, JPEG) and muxing never hold the recording program's
interpreter lock, and two cameras are written on two cores.

The writer is started ahead of the take (:class:`WriterRing`: only the camera's ring of frames is
known then), imports its codecs, attaches the ring and waits.  The program
(:class:`app.core.capture.recorder.CameraRecorder`) then sends ``("open", WriterSpec, open_file)``:
the files of the take; ``None`` (or the program gone) before it ends an unused writer, nothing
written.  Recording, the program puts each frame into a slot of the camera's
:class:`app.core.capture.frame_ring.FrameRing` and sends ``(slot, host_s, device_s)`` down the
``jobs`` pipe (``slot`` −1: a frame that found no free slot, lost, so that its gap is not counted as
the camera's); ``None`` ends the recording.  The writer answers on the ``done`` pipe:

* ``("idle",)`` once started, its ring attached (the program may remove the ring's name then);
* ``("ready",)`` once both files are open, or ``("failed", line)`` when they cannot be;
* ``("frame", slot, bytes_written, write_s, dropped, lost)`` for each frame written (``dropped``: the
  camera's drop just before it, ``{"after_frame", "missing"}``, or None; ``lost``: the frames armcap
  lost just before it, ``{"after_frame", "lost"}``, or None), the slot free again;
* ``("skip", slot)`` for a frame not written after a failed write;
* ``("error", line)`` once, when the file system refuses a write (a full disk): nothing more is
  written and what was written is kept, playable;
* ``("closed", line or None)`` when the files are finished.

A program that dies mid-take (killed, crashed) closes the ``jobs`` pipe: the writer writes the frames
already handed to it and finishes the files whole.  A writer itself killed leaves each file playable
up to its last frame written (:mod:`app.core.capture.video_file` flushes every frame).  The writer
ignores Ctrl+C (the terminal sends it to every process of the program): the program stops it.
"""
from __future__ import annotations

import signal
import time
from dataclasses import dataclass

from app.core.capture.errors import CaptureError
from app.core.capture.frame_ring import FrameRing
from app.core.capture.timestamps import FrameClock, TimestampFile
from app.core.capture.video_file import VideoFile


@dataclass(frozen=True)
class WriterRing:
    """What a writer process is started with: camera ``camera``'s (1-based) ring ``ring_name`` of
    ``slots`` grey frames ``height`` × ``width``."""
    camera: int
    ring_name: str
    slots: int
    height: int
    width: int


@dataclass(frozen=True)
class WriterSpec:
    """The take a started writer writes: its camera into ``video_path`` with ``codec`` and
    ``timestamps_path``."""
    camera: int
    video_path: str
    timestamps_path: str
    codec: str
    fps: float
    width: int
    height: int
    info_line: str
    clock_name: str


def _tell(done, message) -> None:
    try:
        done.send(message)
    except OSError:          # the program is gone: the files are finished all the same
        pass


def run_writer(ring_spec: WriterRing, jobs, done) -> None:
    """The writer process's body (see the module's note)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    ring = FrameRing.attach(ring_spec.ring_name, ring_spec.slots, ring_spec.height, ring_spec.width)
    _tell(done, ("idle",))
    try:
        job = jobs.recv()
    except (EOFError, OSError):          # the program ended before a take: nothing to write
        job = None
    if job is None:
        ring.close()
        return
    _kind, spec, open_file = job
    if (spec.height, spec.width) != (ring_spec.height, ring_spec.width):
        _tell(done, ("failed", (f"camera {spec.camera}: the writer was started for {ring_spec.width}x"
                                f"{ring_spec.height} frames, the camera gives {spec.width}x{spec.height}")))
        ring.close()
        return
    try:
        video = VideoFile(spec.video_path, spec.codec, spec.fps, spec.width, spec.height, open_file=open_file)
    except (OSError, CaptureError) as err:
        _tell(done, ("failed", f"camera {spec.camera}: {spec.video_path}: {getattr(err, 'strerror', None) or err}"))
        ring.close()
        return
    try:
        stamps = TimestampFile(spec.timestamps_path, spec.camera, spec.info_line, spec.clock_name,
                               open_file=open_file)
    except OSError as err:
        video.close(failed=True)
        _tell(done, ("failed", f"camera {spec.camera}: {spec.timestamps_path}: {err.strerror or err}"))
        ring.close()
        return
    _tell(done, ("ready",))
    clock = FrameClock(spec.fps)
    failed: str | None = None
    while True:
        try:
            job = jobs.recv()
        except (EOFError, OSError):      # the program died: finish the files with the frames it gave
            break
        if job is None:
            break
        slot, host_s, device_s = job
        t = device_s if device_s is not None else host_s
        if slot < 0:                         # a frame the program had no slot for: lost, not the camera's drop
            clock.lost_frame(t)
            continue
        if failed is not None:
            _tell(done, ("skip", slot))
            continue
        try:
            w0 = time.perf_counter()
            pts, missing, lost = clock.next(t)
            video.write(ring.frames[slot], pts)
            stamps.row(clock.frames - 1, pts, host_s, device_s, missing, lost)
            _tell(done, ("frame", slot, video.bytes_written, time.perf_counter() - w0,
                         dict(clock.dropped[-1]) if missing else None, dict(clock.lost[-1]) if lost else None))
        except OSError as err:
            where = err.filename or spec.video_path
            failed = (f"camera {spec.camera}: {where}: {err.strerror or err} after {video.frames} frames; "
                      "recording stopped, the frames written are kept")
            _tell(done, ("error", failed))
            _tell(done, ("skip", slot))
    closing = None
    try:
        video.close(failed=failed is not None)
    except OSError as err:
        closing = f"camera {spec.camera}: {spec.video_path}: {err.strerror or err} while finishing the file"
    stamps.close()
    ring.close()
    _tell(done, ("closed", closing))
