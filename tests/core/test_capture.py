"""The capture engine with simulated cameras: frames recorded bit for bit, monotonic time stamps,
the cameras' drops at their frame numbers, a killed take still plays, a full disk stops the take
keeping what was written, the live checks."""
from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.core.capture.checks import LiveChecker, blob_count_line, disk_line
from app.core.capture.errors import CaptureError
from app.core.capture.recorder import Recorder
from app.core.capture.simulated import SimulatedCamera
from app.core.capture.timestamps import offset_from_timestamps, read_timestamps
from app.core.detect.settings import DetectSettings
from app.core.video.source import open_video

ROOT = Path(__file__).resolve().parents[2]


def scene_frames(n: int, seed: int = 0, w: int = 320, h: int = 240) -> list[np.ndarray]:
    """Frames with noise and a bright disc moving: every frame different."""
    import cv2
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        img = np.clip(rng.normal(40, 6, (h, w)), 0, 255).astype(np.uint8)
        cv2.circle(img, (20 + 7 * i % (w - 40), 60 + (3 * i) % 100), 8, 230, -1)
        out.append(img)
    return out


class Recording(SimulatedCamera):
    """A simulated camera that keeps every frame it delivers (what the recorder was given)."""

    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        self.delivered = []

    def read(self):
        f = super().read()
        if f is not None:
            self.delivered.append(f)
        return f


def record(sources, folder, codec="ffv1", open_file=open, writers=None, opened=False) -> Recorder:
    if not opened:
        for s in sources:
            s.open()
    rec = Recorder(sources, folder, codec=codec, open_file=open_file, writers=writers)
    deadline = time.monotonic() + 30
    while not rec.sources_ended() and not rec.error and time.monotonic() < deadline:
        time.sleep(0.02)
    rec.stop()
    for s in sources:
        s.stop()
    return rec


def test_ffv1_frames_equal_the_delivered_frames_and_time_stamps_are_monotonic(tmp_path):
    frames = [scene_frames(24, 1), scene_frames(30, 2)]
    srcs = [Recording(frames=frames[0], fps=30.0, jitter_s=0.004, seed=3), Recording(frames=frames[1], fps=60.0)]
    rec = record(srcs, tmp_path)
    assert rec.error is None
    for s, cam in zip(srcs, rec.cameras):
        assert len(s.delivered) == len(frames[srcs.index(s)])          # nothing dropped by the camera here
        v = open_video(cam.video_path)
        assert len(v) == len(s.delivered) == cam.stats.frames
        assert all(np.array_equal(v.frame(i), f.image) for i, f in enumerate(s.delivered))
        assert cam.stats.armcap_dropped == 0 and cam.stats.camera_dropped == []
        ts = read_timestamps(cam.timestamps_path)
        assert list(ts["frame"]) == list(range(len(v)))
        for col in ("pts", "host_s", "device_s"):
            assert np.all(np.diff(ts[col]) > 0), col
        assert v.findings()["dropped"] == []


def wait_idle(writers, seconds: float = 60.0) -> None:
    deadline = time.monotonic() + seconds
    while not all(w.idle() for w in writers) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert all(w.idle() for w in writers), [w.process.exitcode for w in writers]


def test_writers_started_ahead_record_the_take_bit_for_bit(tmp_path):
    """Writers started before the take (as the Capture dock does while its previews run) wait with their
    ring attached (its name already removed: a kill leaves none behind) and are the ones that record."""
    from app.core.capture.recorder import start_writers
    frames = [scene_frames(20, 5), scene_frames(26, 6)]
    srcs = [Recording(frames=frames[0], fps=30.0), Recording(frames=frames[1], fps=30.0)]
    for s in srcs:
        s.open()
    writers = start_writers(srcs)
    wait_idle(writers)
    assert [w.video_path for w in writers] == [None, None] and not list(tmp_path.iterdir())   # no take yet
    assert not any((Path("/dev/shm") / w.ring_name.lstrip("/")).exists() for w in writers)
    pids = [w.pid for w in writers]
    rec = record(srcs, tmp_path / "take", writers=writers, opened=True)
    assert rec.error is None
    assert [c.pid for c in rec.cameras] == pids and all(c is w for c, w in zip(rec.cameras, writers))
    for s, cam, want in zip(srcs, rec.cameras, frames):
        v = open_video(cam.video_path)
        assert len(v) == len(want) == cam.stats.frames
        assert all(np.array_equal(v.frame(i), f) for i, f in enumerate(want))
        assert cam.process.exitcode == 0
    assert not rec.cameras[0].fits(1, srcs[0])          # a writer records one take


def test_writers_started_for_other_cameras_are_ended_and_an_unused_writer_writes_nothing(tmp_path):
    from app.core.capture.recorder import start_writers
    srcs = [SimulatedCamera(frames=scene_frames(12, c), fps=30.0) for c in range(2)]
    others = [SimulatedCamera(frames=scene_frames(12, c, w=160, h=120), fps=30.0) for c in range(2)]
    for s in srcs + others:
        s.open()
    stale = start_writers(others)
    assert not stale[0].fits(1, srcs[0]) and stale[0].fits(1, others[0]) and not stale[1].fits(1, others[1])
    rec = record(srcs, tmp_path / "take", writers=stale, opened=True)
    assert rec.error is None and [c.stats.frames for c in rec.cameras] == [12, 12]
    assert not set(c.pid for c in rec.cameras) & set(w.pid for w in stale)
    assert all(w.process.exitcode == 0 for w in stale)       # ended, having written nothing
    assert sorted(p.name for p in (tmp_path / "take").iterdir()) == [
        "camera1.mkv", "camera1_timestamps.csv", "camera2.mkv", "camera2_timestamps.csv"]
    unused = start_writers(srcs)
    unused[0].finish()                                       # even before it has started
    wait_idle(unused[1:])
    unused[1].finish()
    assert [w.process.exitcode for w in unused] == [0, 0]


def test_a_camera_that_drops_frames_is_reported_at_the_right_frame_numbers(tmp_path):
    src = Recording(frames=scene_frames(30), fps=30.0, drop={5, 6, 12})
    other = SimulatedCamera(frames=scene_frames(30, 4), fps=30.0)
    rec = record([src, other], tmp_path)
    cam = rec.cameras[0]
    # recorded frames 0-4 are the camera's 0-4; 5, 6 dropped; recorded 5..9 = camera 7..11; 12 dropped
    want = [{"after_frame": 4, "missing": 2}, {"after_frame": 9, "missing": 1}]
    assert cam.stats.camera_dropped == want
    assert rec.cameras[1].stats.camera_dropped == []
    ts = read_timestamps(cam.timestamps_path)
    assert list(np.flatnonzero(ts["dropped_before"])) == [5, 10]
    assert list(ts["dropped_before"][[5, 10]]) == [2, 1]
    v = open_video(cam.video_path)
    assert len(v) == 27
    assert v.findings()["dropped"] == want                            # the gap is in the video's time stamps too
    assert np.array_equal(v.frame(5), src.delivered[5].image)


def test_offset_from_the_host_time_stamps():
    fps = 30.0
    host1 = 0.100 + np.arange(40) / fps + np.random.default_rng(0).uniform(0, 0.004, 40)
    host2 = 0.000 + np.arange(40) / fps          # camera 2 started 3 frames earlier
    assert offset_from_timestamps(host1, np.arange(40), fps, host2, np.arange(40), fps) == 3
    assert offset_from_timestamps(host2, np.arange(40), fps, host1, np.arange(40), fps) == -3


KILL_CHILD = """
import sys, time
sys.path.insert(0, {root!r})
from app.core.capture.recorder import Recorder
from app.core.capture.simulated import SimulatedCamera
from tests.core.test_capture import scene_frames
srcs = [SimulatedCamera(frames=scene_frames(30, c), fps=30.0, loop=True) for c in range(2)]
for s in srcs:
    s.open()
rec = Recorder(srcs, {folder!r}, codec={codec!r})
print(" ".join(str(c.pid) for c in rec.cameras), flush=True)
time.sleep(60)
"""


def start_take_and_kill(folder: Path, codec: str, whole_group: bool) -> list[int]:
    """A take recorded by a child program, SIGKILLed once camera 2 has 20 frames: the program and its
    writer processes (``whole_group``) or the program alone.  Returns the writers' process ids."""
    child = subprocess.Popen([sys.executable, "-c", KILL_CHILD.format(root=str(ROOT), folder=str(folder),
                                                                   codec=codec)],
                             cwd=ROOT, stdout=subprocess.PIPE, text=True, start_new_session=True)
    writers = [int(p) for p in child.stdout.readline().split()]
    ts_file = folder / "camera2_timestamps.csv"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if ts_file.exists() and ts_file.read_text().count("\n") > 5 + 20:
            break
        time.sleep(0.05)
    if whole_group:
        os.killpg(child.pid, signal.SIGKILL)
    else:
        os.kill(child.pid, signal.SIGKILL)
    child.wait()
    child.stdout.close()
    return writers


def gone(pid: int) -> bool:
    """The process has exited (a zombie nobody reaps counts as exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, ProcessLookupError):
        return True


@pytest.mark.parametrize("codec", ["ffv1", "mjpg"])
def test_a_take_killed_mid_recording_leaves_playable_files(tmp_path, codec):
    start_take_and_kill(tmp_path, codec, whole_group=True)
    for c in (1, 2):
        rows = read_timestamps(tmp_path / f"camera{c}_timestamps.csv")["frame"]
        v = open_video(tmp_path / f"camera{c}.{'mkv' if codec == 'ffv1' else 'avi'}")
        assert len(rows) >= 20
        assert len(rows) - 1 <= len(v) <= len(rows)      # the frame being written at the kill may be lost
        want = scene_frames(30, c - 1)
        last = v.frame(len(v) - 1)
        err = np.abs(last.astype(int) - want[(len(v) - 1) % 30]).mean()
        assert err == 0 if codec == "ffv1" else err < 3.0


#: the end of a finished file: Matroska's cues (its index), AVI's idx1 chunk
FINISHED_MARK = {"ffv1": b"\x1c\x53\xbb\x6b", "mjpg": b"idx1"}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("codec", ["ffv1", "mjpg"])
def test_a_program_killed_mid_take_leaves_its_writers_to_finish_the_files_whole(tmp_path, codec):
    writers = start_take_and_kill(tmp_path, codec, whole_group=False)
    deadline = time.monotonic() + 60
    while not all(gone(p) for p in writers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert all(gone(p) for p in writers)
    for c in (1, 2):
        rows = read_timestamps(tmp_path / f"camera{c}_timestamps.csv")["frame"]
        path = tmp_path / f"camera{c}.{'mkv' if codec == 'ffv1' else 'avi'}"
        assert FINISHED_MARK[codec] in path.read_bytes()[-max(4096, 64 * len(rows)):]
        v = open_video(path)
        assert len(rows) >= 20 and len(v) == len(rows)   # every frame handed to the writer is in the file
        want = scene_frames(30, c - 1)
        err = np.abs(v.frame(len(v) - 1).astype(int) - want[(len(v) - 1) % 30]).mean()
        assert err == 0 if codec == "ffv1" else err < 3.0


class FillingDisk:
    """open_file that lets ``limit`` bytes through per file, then refuses as a full disk does."""

    def __init__(self, limit: int):
        self.limit = limit

    def __call__(self, path, mode="wb"):
        return _Full(open(path, mode), self.limit, path)


class _Full:
    def __init__(self, f, limit, path):
        self.f, self.left, self.path = f, limit, path

    def write(self, b):
        if len(b) > self.left:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self.path))
        self.left -= len(b)
        return self.f.write(b)

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_a_disk_that_fills_mid_take_stops_the_recording_and_keeps_what_was_written(tmp_path):
    srcs = [Recording(frames=scene_frames(60, c), fps=30.0) for c in range(2)]
    rec = record(srcs, tmp_path, open_file=FillingDisk(200_000))
    assert "No space left on device" in rec.error and "recording stopped, the frames written are kept" in rec.error
    cam = next(c for c in rec.cameras if c.error)
    assert 0 < cam.stats.frames < 60
    v = open_video(cam.video_path)
    assert cam.stats.frames - 1 <= len(v) <= cam.stats.frames
    assert np.array_equal(v.frame(len(v) - 1), srcs[cam.camera - 1].delivered[len(v) - 1].image)


class SlowDisk:
    """open_file whose video file takes ``delay_s`` per write: a writer that cannot keep up."""

    def __init__(self, delay_s: float):
        self.delay_s = delay_s

    def __call__(self, path, mode="wb"):
        f = open(path, mode)
        return _Slow(f, self.delay_s) if str(path).endswith((".mkv", ".avi")) else f


class _Slow:
    def __init__(self, f, delay_s):
        self.f, self.delay_s = f, delay_s

    def write(self, b):
        time.sleep(self.delay_s)
        return self.f.write(b)

    def __getattr__(self, name):
        return getattr(self.f, name)


def test_frames_armcap_loses_are_told_apart_from_the_cameras_drops(tmp_path, monkeypatch):
    import app.core.capture.frame_ring as ring
    monkeypatch.setattr(ring, "RING_SECONDS", 0.1)           # the smallest ring: 8 frames
    frames = scene_frames(60, 5)
    srcs = [Recording(frames=frames, fps=30.0, drop={40}), SimulatedCamera(frames=scene_frames(60, 6), fps=30.0)]
    rec = record(srcs, tmp_path, open_file=SlowDisk(0.05))   # each writer ~5 frames/s for a 30 frames/s camera
    assert rec.error is None
    for cam, src in zip(rec.cameras, srcs):
        st = cam.stats
        assert st.armcap_dropped > 10
        assert st.frames + st.armcap_dropped == (59 if cam.camera == 1 else 60)
        assert st.n_camera_dropped == (1 if cam.camera == 1 else 0)          # frame 40: the camera's own drop
        ts = read_timestamps(cam.timestamps_path)
        # each gap in the video's time stamps is the camera's drops plus armcap's losses just before the frame
        assert np.array_equal(np.diff(ts["pts"]) - 1, ts["dropped_before"][1:] + ts["lost_before"][1:])
        assert ts["dropped_before"].sum() == st.n_camera_dropped
        lost = sum(d["lost"] for d in st.armcap_dropped_at)
        assert lost == ts["lost_before"].sum() and 0 < lost <= st.armcap_dropped   # after the last frame: no row
        if cam.camera == 1:
            v = open_video(cam.video_path)
            assert len(v) == st.frames
            for k in range(len(v)):                          # each frame is the camera's frame at its pts
                assert np.array_equal(v.frame(k), frames[int(ts["pts"][k])])


def test_simulating_a_missing_file_is_one_line(tmp_path):
    with pytest.raises(CaptureError, match="no such video file"):
        SimulatedCamera(tmp_path / "nothing.avi").open()


def test_live_checks_count_the_blobs_against_the_marker_set():
    import cv2
    img = np.full((240, 320), 30, np.uint8)
    spots = [(40 + 35 * i, 120) for i in range(7)]
    for u, v in spots:
        cv2.circle(img, (u, v), 6, 240, -1)
    chk = LiveChecker(2, 7)
    r = chk.check(img)
    assert r.count_ok and r.count_line == "camera 2: 7 of 7 markers"
    hidden = img.copy()
    cv2.circle(hidden, spots[3], 8, 30, -1)
    r = chk.check(hidden)
    assert not r.count_ok and r.count_line == "camera 2: 6 of 7 — a marker hidden?"
    assert blob_count_line(1, 9, 7)[0].startswith("camera 1: 9 of 7 — a reflection")
    # the threshold is adjustable live: above the markers' grey, none is found
    chk.set_threshold(250)
    assert chk.check(img).count_line == "camera 2: 0 of 7 — 7 markers hidden?"


def test_the_reference_marker_moved_says_the_camera_was_bumped():
    import cv2
    img = np.full((240, 320), 30, np.uint8)
    cv2.circle(img, (300, 220), 6, 240, -1)                # the reference marker, 5 px from its place
    chk = LiveChecker(1, 0, DetectSettings(), reference_uv=(295.0, 220.0))
    r = chk.check(img)
    assert not r.reference_ok and "5.0 px from its place at calibration" in r.reference_line and "bumped" in r.reference_line
    assert r.count_line == "camera 1: 0 of 0 markers"       # the reference marker is not a body marker
    ok = LiveChecker(1, 0, reference_uv=(300.0, 220.0)).check(img)
    assert ok.reference_ok


def test_disk_time_left_at_the_rate_written():
    line, left = disk_line(36_000_000_000, 10_000_000)
    assert left == 3600 and line == "disk: 36.0 GB free, 1 h 00 min at this rate (10.0 MB/s)"


def test_a_writer_process_killed_mid_take_stops_the_recording_and_keeps_what_it_wrote(tmp_path):
    srcs = [SimulatedCamera(frames=scene_frames(30, c), fps=30.0, loop=True) for c in range(2)]
    for s in srcs:
        s.open()
    rec = Recorder(srcs, tmp_path, codec="ffv1")
    cam = rec.cameras[0]
    deadline = time.monotonic() + 30
    while cam.stats.frames < 10 and time.monotonic() < deadline:
        time.sleep(0.02)
    os.kill(cam.pid, signal.SIGKILL)
    assert rec.stopped.wait(10)
    rec.stop()
    for s in srcs:
        s.stop()
    assert rec.error.startswith("camera 1: the writer process ended unexpectedly (exit code -9) after ")
    assert rec.error.endswith("recording stopped, the frames written are kept")
    rows = read_timestamps(cam.timestamps_path)["frame"]
    v = open_video(cam.video_path)
    assert len(rows) >= 10 and len(rows) - 1 <= len(v) <= len(rows)
    assert np.array_equal(v.frame(len(v) - 1), scene_frames(30, 0)[(len(v) - 1) % 30])
    assert rec.cameras[1].error is None and rec.cameras[1].stats.frames > 0    # camera 2's file is whole
    assert len(open_video(rec.cameras[1].video_path)) == rec.cameras[1].stats.frames


def test_too_little_shared_memory_for_the_frames_is_one_line():
    from app.core.capture.frame_ring import ring_slots
    assert ring_slots(60.0, 1024, 1280, 1, shm_free=1 << 34) == 120          # 2 s of frames
    assert ring_slots(60.0, 1024, 1280, 1, shm_free=100 << 20) == 40         # half the room there is (50 MiB)
    with pytest.raises(CaptureError, match=r"camera 2: /dev/shm has 16 MB free, too little .* --shm-size"):
        ring_slots(60.0, 1024, 1280, 2, shm_free=15 << 20)


_SCRIPT = """
import time
import numpy as np
from app.core.capture.recorder import Recorder
from app.core.capture.simulated import SimulatedCamera

def main():
    frames = [np.full((48, 64), i, np.uint8) for i in range(10)]
    srcs = [SimulatedCamera(frames=frames, fps=30.0) for _ in range(2)]
    for s in srcs:
        s.open()
    rec = Recorder(srcs, {out!r})
    time.sleep(0.3)
    rec.stop()
    for s in srcs:
        s.stop()
    print("recorded", rec.cameras[0].stats.frames)
{call}
"""


@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_that_records_without_a_main_guard_is_told_why_its_writers_ended(tmp_path, guarded):
    call = 'if __name__ == "__main__":\n    main()' if guarded else "main()"
    script = tmp_path / "record.py"
    script.write_text(_SCRIPT.format(out=str(tmp_path / "take"), call=call))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=120)
    if guarded:
        assert r.returncode == 0 and r.stdout.startswith("recorded"), r.stderr[-800:]
    else:
        assert r.returncode != 0
        assert "a script that records must make its Recorder under 'if __name__ == \"__main__\":'" \
            in r.stderr.strip().splitlines()[-1]
