"""Recording a take: each camera written by a process of its own, both started together.

A camera's frames are copied, as they arrive, into a slot of its ring in shared memory
(:class:`app.core.capture.frame_ring.FrameRing`; the camera's reading thread never waits) and
written by its writer process (:func:`app.core.capture.writer_process.run_writer`): the video frame
and its row of the time-stamp side file.  Encoding and muxing thus never hold this program's
interpreter lock, and the two cameras are written on two cores.  Counted live: frames written,
frames the camera dropped (gaps in its time stamps, at their frame numbers), frames armcap itself
dropped (no free slot: the writer fell :data:`app.core.capture.frame_ring.RING_SECONDS` behind),
bytes written.  A write the file system refuses (a full disk) stops the whole recording: what was
written is kept and playable, and :attr:`Recorder.error` says why.  ``stop()`` writes the files whole.
The writer processes may be started ahead (:func:`start_writers`, as the Capture dock does when its
previews start and after each take), so that recording starts without waiting for them.
"""
from __future__ import annotations

import multiprocessing
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.capture.camera_source import CameraSource
from app.core.capture.errors import CaptureError
from app.core.capture.frame_ring import FrameRing, ring_slots
from app.core.capture.frames import CapturedFrame
from app.core.capture.video_file import CODECS
from app.core.capture.writer_process import WriterRing, WriterSpec, run_writer

#: seconds a writer process may take to start (import its codecs, open its files)
START_TIMEOUT_S = 120.0


@dataclass
class CameraStats:
    """Live counts of one camera's recording."""
    frames: int = 0
    bytes: int = 0
    camera_dropped: list = field(default_factory=list)     # {"after_frame", "missing"} (recorded frame numbers)
    armcap_dropped: int = 0
    armcap_dropped_at: list = field(default_factory=list)  # {"after_frame", "lost"} (recorded frame numbers)
    write_s: float = 0.0                                   # seconds the writer spent writing (encode + file)

    @property
    def n_camera_dropped(self) -> int:
        return sum(d["missing"] for d in self.camera_dropped)


def writer_context():
    """Writer processes are spawned: safe from a program with threads (the cameras', a window's)."""
    return multiprocessing.get_context("spawn")


def _main_is_a_script() -> bool:
    """The program was started as a script file (which a spawned process runs again on import)."""
    import sys
    main = sys.modules.get("__main__")
    return bool(getattr(main, "__file__", None)) and getattr(main, "__spec__", None) is None


class CameraRecorder:
    """One camera's writer process and the program's side of it.  Made ahead of the take (the process
    starts and imports its codecs while the operator looks at the previews: :func:`start_writers`),
    then :meth:`open` gives it the take's files, :meth:`wait_ready` waits for them to be open,
    ``put(frame)`` from the camera's thread once :meth:`begin` has set the recording's zero, and
    ``finish()`` at the end (also of a writer never opened)."""

    def __init__(self, camera: int, source: CameraSource):
        info = source.info
        self.camera, self.source, self.codec = camera, source, None
        self.video_path: Path | None = None
        self.timestamps_path: Path | None = None
        self.size = (int(info.width), int(info.height))
        self.t0 = float("inf")
        self.stats = CameraStats()
        self.error: str | None = None
        self._on_error = None
        self._accepting = False
        self._opened = False
        self._idle = False
        self._send_lock = threading.Lock()
        slots = ring_slots(info.fps, info.height, info.width, camera)
        self._ring = FrameRing.create(slots, info.height, info.width)
        self._free: queue.SimpleQueue = queue.SimpleQueue()
        for s in range(slots):
            self._free.put(s)
        ring = WriterRing(camera, self._ring.name, slots, int(info.height), int(info.width))
        ctx = writer_context()
        jobs_r, self._jobs = ctx.Pipe(duplex=False)
        self._done, done_w = ctx.Pipe(duplex=False)
        self.process = ctx.Process(target=run_writer, args=(ring, jobs_r, done_w),
                                   name=f"armcap writer camera {camera}", daemon=True)
        try:
            self.process.start()
        except BaseException:
            self._ring.close()
            self._ring.unlink()
            raise
        finally:
            jobs_r.close()          # the writer holds these ends: their closing is its end (EOF)
            done_w.close()
        self._collector: threading.Thread | None = None
        self._finished = False

    @property
    def pid(self) -> int | None:
        return self.process.pid

    @property
    def ring_name(self) -> str:
        """The name of the camera's ring of frames in shared memory (removed once the writer holds it)."""
        return self._ring.name

    def idle(self) -> bool:
        """True once the writer has started and waits for a take (asked without waiting); its ring's
        name is removed then (both sides hold the ring: no name left behind by a kill)."""
        if not self._idle and not self._opened and not self._finished:
            try:
                if self._done.poll(0):
                    self._answer(0)
            except (EOFError, OSError):
                pass
        return self._idle

    def fits(self, camera: int, source: CameraSource) -> bool:
        """This writer, not yet given a take and still running, was started for ``source`` as camera ``camera``."""
        info = source.info
        return (self.camera == camera and self.source is source and not self._opened and not self._finished
                and self.size == (int(info.width), int(info.height)) and self.process.is_alive())

    def _answer(self, timeout_s: float):
        """The writer's next answer other than ``("idle",)`` (None when none came in ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while self._done.poll(max(0.0, deadline - time.monotonic())):
            msg = self._done.recv()
            if msg[0] != "idle":
                return msg
            self._idle = True
            self._ring.unlink()
        return None

    def open(self, folder, codec: str, on_error, open_file=open) -> None:
        """Give the writer its take: ``camera<N>.mkv|avi`` and ``camera<N>_timestamps.csv`` in ``folder``."""
        info = self.source.info
        self.codec = codec
        self.video_path = Path(folder) / f"camera{self.camera}{CODECS[codec]}"
        self.timestamps_path = Path(folder) / f"camera{self.camera}_timestamps.csv"
        self._on_error = on_error
        clock_name = "the simulated camera's clock" if info.kind == "simulated" else f"{info.backend} buffer time"
        spec = WriterSpec(self.camera, str(self.video_path), str(self.timestamps_path), codec, float(info.fps),
                          int(info.width), int(info.height), info.describe(), clock_name)
        self._opened = True
        try:
            self._jobs.send(("open", spec, open_file))
        except OSError:                 # the writer is gone: wait_ready says how it ended
            pass

    def wait_ready(self, timeout_s: float = START_TIMEOUT_S) -> None:
        """Wait until the writer has its files open; refused in one line when it cannot open them."""
        why = f"did not start within {timeout_s:g} s"
        try:
            msg = self._answer(timeout_s)
            if msg is not None:
                if msg[0] == "ready":
                    self._ring.unlink()
                    self._collector = threading.Thread(target=self._collect, name=f"writer camera {self.camera} results",
                                                       daemon=True)
                    self._collector.start()
                    return
                raise CaptureError(f"{msg[1]}; nothing recorded")
        except (EOFError, OSError):
            self.process.join(5.0)
            why = f"ended as it started (exit code {self.process.exitcode})"
            if self.process.exitcode == 1 and _main_is_a_script():
                why += (" - writer processes are spawned and import the main script again, so a script "
                        "that records must make its Recorder under 'if __name__ == \"__main__\":'")
        raise CaptureError(f"camera {self.camera}: the writer process {why}; nothing recorded")

    def begin(self, t0: float) -> None:
        """Record this camera's frames that arrive from ``t0`` (the host's monotonic clock) on."""
        self.t0 = float(t0)
        self._accepting = True

    def put(self, frame: CapturedFrame) -> None:
        if not self._accepting or frame.host_s < self.t0:
            return
        try:
            slot = self._free.get_nowait()
        except queue.Empty:
            self.stats.armcap_dropped += 1
            slot = -1                      # the writer is told, so the gap is not counted as the camera's
        with self._send_lock:
            if not self._accepting:
                if slot >= 0:
                    self._free.put(slot)
                return
            if slot >= 0:
                np.copyto(self._ring.frames[slot], frame.image)
            try:
                self._jobs.send((slot, frame.host_s - self.t0, frame.device_s))
            except OSError:              # the writer died: its answers' end says so (see _collect)
                self._accepting = False

    def _fail(self, message: str) -> None:
        self._accepting = False
        if self.error is None:
            self.error = message
            if self._on_error is not None:
                self._on_error(message)

    def _collect(self) -> None:
        """The writer's answers: counts, slots given back, its error."""
        while True:
            try:
                msg = self._done.recv()
            except (EOFError, OSError):
                self.process.join(5.0)
                self._fail(f"camera {self.camera}: the writer process ended unexpectedly (exit code "
                           f"{self.process.exitcode}) after {self.stats.frames} frames; recording stopped, "
                           "the frames written are kept")
                return
            kind = msg[0]
            if kind == "frame":
                _k, slot, nbytes, write_s, dropped, lost = msg
                st = self.stats
                st.frames += 1
                st.bytes = nbytes
                st.write_s += write_s
                if dropped is not None:
                    st.camera_dropped = st.camera_dropped + [dropped]
                if lost is not None:
                    st.armcap_dropped_at = st.armcap_dropped_at + [lost]
                self._free.put(slot)
            elif kind == "skip":
                self._free.put(msg[1])
            elif kind == "error":
                self._fail(msg[1])
            elif kind == "closed":
                if msg[1] is not None:
                    self._fail(msg[1])
                return

    def finish(self) -> None:
        """Stop taking frames; the writer writes what it was given and closes the files (once)."""
        if self._finished:
            return
        self._finished = True
        with self._send_lock:
            self._accepting = False
            try:
                self._jobs.send(None)
            except OSError:
                pass
        if self._collector is not None:
            self._collector.join()
        self.process.join(30.0)
        if self.process.is_alive():  # pragma: no cover - a writer that hangs after its files are closed
            self.process.terminate()
            self.process.join(5.0)
        for conn in (self._jobs, self._done):
            conn.close()
        self._ring.close()
        self._ring.unlink()


def start_writers(sources: list[CameraSource]) -> list[CameraRecorder]:
    """A writer process for each (open) source, started now for a :class:`Recorder` made later
    (``writers=``): a process takes a second or two to start and import its codecs, which Record then
    does not wait for.  Writers never given to a Recorder are ended with ``finish()``."""
    out: list[CameraRecorder] = []
    try:
        for c, s in enumerate(sources):
            out.append(CameraRecorder(c + 1, s))
    except BaseException:
        for w in out:
            w.finish()
        raise
    return out


class Recorder:
    """Both (all) cameras recorded into ``folder`` (created): ``camera<N>.mkv|avi`` and
    ``camera<N>_timestamps.csv``.  The sources must be open; they are started here when not yet
    running (a preview may already run them).  The writers are those of ``writers`` started ahead
    for these sources (:func:`start_writers`; the Recorder owns them: one that does not fit its
    camera is ended) or else started here; once every one has its files open, every camera's frames
    from one common instant on are recorded, so the host time stamps of the two files share one zero."""

    def __init__(self, sources: list[CameraSource], folder, codec: str = "ffv1", open_file=open,
                 writers: list[CameraRecorder] | None = None):
        spare = list(writers or [])
        if codec not in CODECS:
            for w in spare:
                w.finish()
            raise CaptureError(f"--codec {codec}: choose one of {', '.join(CODECS)}")
        self.folder = Path(folder)
        self.sources, self.codec = list(sources), codec
        self.error: str | None = None
        self.stopped = threading.Event()
        self.cameras: list[CameraRecorder] = []
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            for c, s in enumerate(self.sources):
                w = next((w for w in spare if w.fits(c + 1, s)), None)
                if w is not None:
                    spare.remove(w)
                self.cameras.append(w if w is not None else CameraRecorder(c + 1, s))
            for w in spare:
                w.finish()
            spare = []
            for cam in self.cameras:
                cam.open(self.folder, codec, self._failed, open_file=open_file)
            for cam in self.cameras:
                cam.wait_ready()
        except BaseException:
            for cam in self.cameras + spare:
                cam.finish()
            raise
        self.t0 = time.monotonic()
        self.started_wall = time.time()
        for cam in self.cameras:
            cam.begin(self.t0)
        for s, cam in zip(self.sources, self.cameras):
            if getattr(s, "_thread", None) is None:
                s.start(cam.put)
            else:
                s.set_deliver(cam.put)
        self.ended_s: float | None = None

    def _failed(self, message: str) -> None:
        if self.error is None:
            self.error = message
        self.stopped.set()
        for s in self.sources:
            s.set_deliver(None)

    @property
    def elapsed_s(self) -> float:
        return (self.ended_s if self.ended_s is not None else time.monotonic()) - self.t0

    def sources_ended(self) -> bool:
        """Every camera stopped giving frames (a simulated camera at its video's end, a camera unplugged)."""
        return all(s.ended.is_set() for s in self.sources)

    def stop(self) -> None:
        """Stop recording (the cameras keep running for the preview) and write the files whole."""
        if self.ended_s is None:
            self.ended_s = time.monotonic()
        for s in self.sources:
            s.set_deliver(None)
        for cam in self.cameras:
            cam.finish()
        self.stopped.set()
        for s in self.sources:
            if s.error and self.error is None:
                self.error = s.error

    def write_rate(self) -> float:
        """Bytes per second written so far, all cameras."""
        t = max(self.elapsed_s, 1e-6)
        return sum(c.stats.bytes for c in self.cameras) / t


def free_bytes(folder) -> int:
    """Bytes free on the disk of ``folder`` (for the disk check)."""
    st = os.statvfs(folder)
    return int(st.f_bavail * st.f_frsize)
