"""A live camera: frames read one after another on a thread of its own and handed to a callback.

Subclasses (:class:`app.core.capture.opencv_camera.OpenCVCamera`,
:class:`app.core.capture.simulated.SimulatedCamera`) implement :meth:`CameraSource.read`, a blocking
read of the next frame.  :meth:`start` runs the reads on a thread and calls ``deliver(frame)`` for
each; the callback must not block (the recorder queues the frame).  The newest frame is always
available to a preview as :attr:`latest`, at whatever rate the preview asks for it.
"""
from __future__ import annotations

import threading
from typing import Callable

from app.core.capture.frames import CameraInfo, CapturedFrame


class CameraSource:
    """Base class: ``info`` is set by ``open``; ``read()`` returns the next frame or None at the end."""

    info: CameraInfo

    def __init__(self):
        self.latest: CapturedFrame | None = None
        self.error: str | None = None           # why the reads ended early (a camera unplugged ...)
        self.ended = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._deliver: Callable[[CapturedFrame], None] | None = None

    # subclasses ------------------------------------------------------------------------
    def open(self) -> CameraInfo:  # pragma: no cover - abstract
        raise NotImplementedError

    def read(self) -> CapturedFrame | None:  # pragma: no cover - abstract
        raise NotImplementedError

    def close(self) -> None:
        pass

    # the reading thread ----------------------------------------------------------------
    def set_deliver(self, deliver: Callable[[CapturedFrame], None] | None) -> None:
        """Where each new frame goes from now on (None: only :attr:`latest`)."""
        self._deliver = deliver

    def start(self, deliver: Callable[[CapturedFrame], None] | None = None) -> None:
        self._deliver = deliver
        self._stop.clear()
        self.ended.clear()
        self._thread = threading.Thread(target=self._run, name=f"camera {self.info.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                f = self.read()
                if f is None:
                    break
                self.latest = f
                d = self._deliver
                if d is not None:
                    d(f)
        except Exception as err:  # noqa: BLE001 - a camera failing mid-take becomes a message
            self.error = f"camera {self.info.name}: {type(err).__name__}: {err}"
        finally:
            self.ended.set()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None
        self.close()
