"""A ring of frame slots in shared memory: one camera's frames handed from the program to its writer
process without pickling or piping them (one copy into a slot; the writer reads the slot in place).

The program owns the ring (:meth:`FrameRing.create`, :meth:`FrameRing.unlink` at the end); the writer
process attaches to it by name (:meth:`FrameRing.attach`).  Which slots are free is kept by the
program: a slot is taken for each frame that arrives and given back when the writer says it wrote it.
"""
from __future__ import annotations

import os
import shutil
from multiprocessing import shared_memory

import numpy as np

from app.core.capture.errors import CaptureError

#: seconds of frames a camera's ring holds before armcap drops one (the writer fell that far behind)
RING_SECONDS = 2.0
#: at least this many slots whatever the frame rate
MIN_SLOTS = 8
#: at most this many bytes of frames per camera (2 s of 1280 × 1024 at 60 frames/s is 157 MB)
MAX_RING_BYTES = 320 << 20
#: where POSIX shared memory lives on Linux (a tmpfs that a container may keep small)
SHM_DIR = "/dev/shm"


def ring_slots(fps: float, height: int, width: int, camera: int, shm_free: int | None = None) -> int:
    """How many frames camera ``camera``'s ring holds: :data:`RING_SECONDS` of frames (at least
    :data:`MIN_SLOTS`), within :data:`MAX_RING_BYTES` and half the shared memory free (Linux: a slot
    beyond the tmpfs's room would kill the program when written).  Too little room for
    :data:`MIN_SLOTS` frames is refused, naming the room."""
    frame = int(height) * int(width)
    want = max(MIN_SLOTS, int(round(RING_SECONDS * float(fps))))
    cap = MAX_RING_BYTES // frame
    if shm_free is None and os.path.isdir(SHM_DIR):
        shm_free = shutil.disk_usage(SHM_DIR).free
    if shm_free is not None:
        cap = min(cap, (shm_free // 2) // frame)
    if cap < MIN_SLOTS:
        need = MIN_SLOTS * frame * 2
        raise CaptureError(f"camera {camera}: {SHM_DIR} has {(shm_free or 0) / 1e6:.0f} MB free, too little to hold "
                           f"the frames being written ({need / 1e6:.0f} MB needed at {width}x{height}); free it "
                           "or enlarge it (a container: --shm-size=1g), or choose a smaller --size")
    return min(want, cap)


class FrameRing:
    """``slots`` grey frames ``(height, width)`` uint8 in one shared-memory block; :attr:`frames` is the
    ``(slots, height, width)`` array over it."""

    def __init__(self, shm: shared_memory.SharedMemory, slots: int, height: int, width: int, owner: bool):
        self.shm, self.slots, self.height, self.width, self.owner = shm, int(slots), int(height), int(width), owner
        self.frames = np.ndarray((self.slots, self.height, self.width), np.uint8, buffer=shm.buf)

    @property
    def name(self) -> str:
        return self.shm.name

    @classmethod
    def create(cls, slots: int, height: int, width: int) -> "FrameRing":
        shm = shared_memory.SharedMemory(create=True, size=int(slots) * int(height) * int(width))
        return cls(shm, slots, height, width, owner=True)

    @classmethod
    def attach(cls, name: str, slots: int, height: int, width: int) -> "FrameRing":
        """The ring made by the program (the writer process's side)."""
        return cls(shared_memory.SharedMemory(name=name), slots, height, width, owner=False)

    def close(self) -> None:
        """Let go of the memory (the array first: the block cannot close while it is viewed)."""
        self.frames = None
        try:
            self.shm.close()
        except BufferError:  # pragma: no cover - a view still held somewhere; the OS frees it at exit
            pass

    def unlink(self) -> None:
        """The owner removes the block's name once the writer has attached (the memory stays until both let go)."""
        try:
            self.shm.unlink()
        except FileNotFoundError:
            pass
