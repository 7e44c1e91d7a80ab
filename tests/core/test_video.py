"""Frame-exact video: every frame read must be the frame its number names.

The videos are generated here and carry their own frame number in their
pixels (see ``conftest_video``), so each read is checked against the truth.
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
from fractions import Fraction

import av
import cv2
import numpy as np
import pytest

from app import cli
from app.core.errors import ArmcapError, VideoError
from app.core.video import source as video
from app.core.video.probe import probe
from app.core.video.source import FrameIndexError, open_video, timing_findings
from app.core.video.writer import write_video

from .conftest_video import mux_mjpeg, patch_avi_frame_count, read_stamp, stamped_frames

N = 300


@pytest.fixture(scope="module")
def clips(tmp_path_factory):
    """MJPG in AVI and H.264 (2 B-frames, 250-frame GOP) in MP4, 300 stamped frames of 320×240."""
    d = tmp_path_factory.mktemp("clips")
    paths = {"mjpg": d / "clip.avi", "h264": d / "clip.mp4"}
    assert write_video(paths["mjpg"], stamped_frames(N), 25, "mjpeg") == N
    assert write_video(paths["h264"], stamped_frames(N), 25, "h264") == N
    return paths


@pytest.fixture(scope="module")
def reference(clips):
    """Every frame of each clip by plain sequential decoding (``(N, H, W)`` uint8)."""
    out = {}
    for kind, path in clips.items():
        with open_video(path) as src:
            out[kind] = np.stack([src.frame(i) for i in range(len(src))])
    return out


def test_h264_clip_really_has_b_frames_and_a_long_gop(clips):
    with av.open(str(clips["h264"])) as c:
        frames = list(c.decode(video=0))
    assert 3 in {int(f.pict_type) for f in frames}  # AV_PICTURE_TYPE_B
    assert sum(f.key_frame for f in frames) < 10


@pytest.mark.parametrize("kind", ["mjpg", "h264"])
def test_properties(clips, kind):
    with open_video(clips[kind]) as src:
        assert (len(src), src.n_frames, src.width, src.height, src.fps) == (N, N, 320, 240, 25.0)
        assert src.codec == {"mjpg": "mjpeg", "h264": "h264"}[kind]
        assert src.findings() == {"vfr": False, "duplicated": [], "dropped": []}
        assert src.time_s(0) == 0.0 and src.time_s(250) == pytest.approx(10.0)
        img = src.frame(0)
        assert img.shape == (240, 320) and img.dtype == np.uint8 and not img.flags.writeable


@pytest.mark.parametrize("kind", ["mjpg", "h264"])
def test_fifty_random_seeks_are_exact(clips, kind):
    rng = np.random.default_rng(20240601)
    with open_video(clips[kind]) as src:
        for i in rng.integers(0, N, 50):
            assert read_stamp(src.frame(int(i))) == i


@pytest.mark.parametrize("kind", ["mjpg", "h264"])
def test_sequential_stamps_and_random_access_pixel_identical(clips, reference, kind):
    assert [read_stamp(f) for f in reference[kind]] == list(range(N))
    rng = np.random.default_rng(5)
    with open_video(clips[kind], cache_size=4) as src:
        for i in rng.choice(N, 25, replace=False).tolist() + [N - 1, 0, 249, 250, 251]:
            assert np.array_equal(src.frame(i), reference[kind][i]), i


def test_steps_do_not_seek_and_back_steps_use_the_cache(clips, monkeypatch):
    with open_video(clips["h264"], cache_size=32) as src:
        seeks = []
        real_seek = src._seek
        monkeypatch.setattr(src, "_seek", lambda i: (seeks.append(i), real_seek(i)))
        assert read_stamp(src.frame(150)) == 150  # within the first GOP: decodes on from frame 0
        seeks.clear()
        for i in range(151, 171):  # +1 steps continue the decoder
            assert read_stamp(src.frame(i)) == i
        for i in range(169, 140, -1):  # -1 steps: cache of frames around the cursor
            assert read_stamp(src.frame(i)) == i
        assert seeks == []
        for i in range(N - 1, 199, -1):  # a long walk backwards: one seek per ~cache_size frames
            assert read_stamp(src.frame(i)) == i
        assert 1 <= len(seeks) <= 100 // 30 + 2


def test_frame_out_of_range(clips):
    with open_video(clips["mjpg"]) as src:
        for bad in (-1, N, 10**6):
            with pytest.raises(FrameIndexError, match=rf"clip\.avi: frame {bad} is outside 0\.\.{N - 1}"):
                src.frame(bad)
        assert issubclass(FrameIndexError, IndexError) and issubclass(FrameIndexError, ArmcapError)


def test_frame_count_ignores_lying_or_missing_metadata(clips, tmp_path):
    for claimed in (1000, 100):
        liar = tmp_path / f"liar{claimed}.avi"
        liar.write_bytes(clips["mjpg"].read_bytes())
        patch_avi_frame_count(liar, claimed)
        info = probe(liar)
        assert info["metadata_frames"] == claimed and info["frames"] == N
        with open_video(liar) as src:
            assert read_stamp(src.frame(N - 1)) == N - 1
    mkv = mux_mjpeg(tmp_path / "no_count.mkv", 40)  # Matroska stores no frame count
    info = probe(mkv)
    assert info["metadata_frames"] == 0 and info["frames"] == 40


def test_packets_without_pts_are_counted_by_decoding(clips, tmp_path):
    raw = tmp_path / "raw.h264"  # an elementary stream: no timestamps, no seeking
    with av.open(str(clips["h264"])) as src, av.open(str(raw), "w", format="h264") as out:
        ostream = out.add_stream_from_template(src.streams.video[0])
        for p in src.demux(video=0):
            if p.size:
                p.stream = ostream
                out.mux(p)
    with open_video(raw) as src, src.reopen() as again:
        assert len(src) == N and src.fps == 25.0 and src.time_s(25) == pytest.approx(1.0)
        for i in (299, 17, 18, 16, 250):
            assert read_stamp(src.frame(i)) == i
        assert (len(again), again.fps, again.time_s(25)) == (N, 25.0, pytest.approx(1.0))
        assert read_stamp(again.frame(123)) == 123


def test_image_folder_source(tmp_path):
    folder = tmp_path / "seq"
    folder.mkdir()
    for i, img in enumerate(stamped_frames(12)):  # names not zero-padded: natural order matters
        if i != 7:  # frame_7 is missing: a dropped frame
            cv2.imwrite(str(folder / f"frame_{i}.png"), img)
    (folder / "notes.txt").write_text("not an image")
    with open_video(folder, fps=50) as src:
        assert (len(src), src.width, src.height, src.codec, src.kind) == (11, 320, 240, "png", "images")
        assert [read_stamp(src.frame(i)) for i in range(11)] == [0, 1, 2, 3, 4, 5, 6, 8, 9, 10, 11]
        assert src.findings()["dropped"] == [{"after_frame": 6, "missing": 1}]
        assert src.time_s(7) == pytest.approx(8 / 50)
        assert read_stamp(src.frame(3)) == 3  # random access, backwards
    info = probe(folder)
    assert info["source"] == "images" and info["frames"] == 11 and info["vfr"] is True
    jpg = tmp_path / "jpg"
    jpg.mkdir()
    for i, img in enumerate(stamped_frames(3)):
        cv2.imwrite(str(jpg / f"img{i:03d}.jpg"), img)
    (jpg / "img003.jpg").write_bytes(b"broken")
    with open_video(jpg) as src:
        assert read_stamp(src.frame(2)) == 2 and src.codec == "jpeg"
        with pytest.raises(VideoError, match=r"frame 3 \(img003\.jpg\)"):
            src.frame(3)
    (tmp_path / "empty").mkdir()
    with pytest.raises(VideoError, match=r"empty: the folder holds no PNG, TIFF or JPEG"):
        open_video(tmp_path / "empty")


def test_dropped_frames_and_vfr_are_reported_by_frame_number(tmp_path):
    pts = [i + 2 * (i >= 60) + (i >= 90) for i in range(120)]  # 2 lost after frame 59, 1 after 89
    path = tmp_path / "dropped.mp4"
    write_video(path, stamped_frames(120), 25, "h264", pts=pts)
    with open_video(path) as src:
        assert len(src) == 120 and src.fps == 25.0
        assert src.findings() == {"vfr": True, "duplicated": [],
                                  "dropped": [{"after_frame": 59, "missing": 2}, {"after_frame": 89, "missing": 1}]}
        assert src.time_s(60) == pytest.approx(62 / 25) and src.time_s(119) == pytest.approx(122 / 25)
        for i in (100, 60, 59, 61, 90, 89):  # frame numbers stay consecutive across the gaps
            assert read_stamp(src.frame(i)) == i
    steps = np.where(np.arange(30) % 2, 45, 40)  # VFR without drops, millisecond ticks
    vfr = mux_mjpeg(tmp_path / "vfr.mkv", 30, pts=np.concatenate([[0], np.cumsum(steps[:-1])]), time_base=Fraction(1, 1000))
    assert probe(vfr)["vfr"] is True and probe(vfr)["dropped"] == []


def test_duplicated_pts_are_reported_and_still_exact(tmp_path):
    pts = [0, 1, 2, 3, 3, 4, 5, 6, 7, 8, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]
    path = mux_mjpeg(tmp_path / "dup.mkv", 20, pts=pts)
    with open_video(path) as src:
        f = src.findings()
        assert f["duplicated"] == [4] and f["dropped"] == [{"after_frame": 9, "missing": 1}] and f["vfr"]
        for i in (4, 3, 19, 10, 9, 5, 4):
            assert read_stamp(src.frame(i)) == i


def test_timing_findings_pure():
    ms = np.round(np.arange(100) * 1000 / 29.97).astype(int)  # 29.97 fps rounded to 1 ms: not VFR
    assert timing_findings(ms, 29.97, 0.001) == {"vfr": False, "duplicated": [], "dropped": []}
    assert timing_findings([0, 1, 1, 2, 5, 6], 25, 1 / 25) == {
        "vfr": True, "duplicated": [2], "dropped": [{"after_frame": 3, "missing": 2}]}


@pytest.mark.parametrize("case", ["empty", "half_mp4", "half_avi", "text", "missing"])
def test_bad_input_gives_video_error_naming_the_file(clips, tmp_path, case):
    if case == "empty":
        path = tmp_path / "empty.mp4"
        path.write_bytes(b"")
        reason = "empty"
    elif case in ("half_mp4", "half_avi"):
        src = clips["h264" if case == "half_mp4" else "mjpg"]
        data = src.read_bytes()
        path = tmp_path / f"half{src.suffix}"
        path.write_bytes(data[: len(data) // 2])
        reason = "moov atom not found" if case == "half_mp4" else "truncated"
    elif case == "text":
        path = tmp_path / "notes.mp4"
        path.write_text("these are my notes, not a video\n" * 20)
        reason = "not a video: it is a text file"
    else:
        path = tmp_path / "nothing.avi"
        reason = "no such file"
    with pytest.raises(VideoError) as err:
        open_video(path)
    assert str(path) in str(err.value) and reason in str(err.value)
    assert cli.main(["probe", str(path)]) == 2


def test_corrupt_frame_in_the_middle_does_not_stop_stepping(tmp_path):
    path = mux_mjpeg(tmp_path / "corrupt.avi", 60, garbage_at={30})
    with open_video(path) as src:
        got = []
        for i in range(25, 36):
            try:
                got.append(read_stamp(src.frame(i)))
            except VideoError as err:
                assert "frame 30 cannot be decoded" in str(err) and str(path) in str(err)
                got.append(None)
        assert got == [25, 26, 27, 28, 29, None, 31, 32, 33, 34, 35]
        with pytest.raises(VideoError, match="frame 30"):
            src.frame(30)  # by seeking, too
        assert read_stamp(src.frame(29)) == 29 and read_stamp(src.frame(31)) == 31
    info = probe(path, decode=True)
    assert info["undecodable"] == [30] and info["decoded"] == 59
    with open_video(path) as src:
        ticks = []
        assert src.scan(progress=lambda done, total: ticks.append((done, total))) == [30]
        assert ticks[-1] == (60, 60)
        assert src.scan(should_stop=lambda: True) == []


def test_corrupt_h264_frames_are_named(clips, tmp_path):
    with av.open(str(clips["h264"])) as c:
        where = {p.pts: (p.pos, p.size) for p in c.demux(video=0) if p.size}
        tick = 1 / (c.streams.video[0].time_base * 25)
    data = bytearray(clips["h264"].read_bytes())
    rng = np.random.default_rng(3)
    for i in (150, 151):  # overwrite two frames' bytes inside the file with noise
        pos, size = where[int(i * tick)]
        data[pos:pos + size] = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
    path = tmp_path / "corrupt.mp4"
    path.write_bytes(bytes(data))
    with open_video(path) as src:
        assert src.scan() == [150, 151]
        assert read_stamp(src.frame(152)) == 152 and read_stamp(src.frame(149)) == 149
        with pytest.raises(VideoError, match=r"corrupt\.mp4: frame 151 cannot be decoded"):
            src.frame(151)


def test_write_video_without_the_encoder(tmp_path, monkeypatch):
    monkeypatch.setattr(video.av, "codecs_available", {"mjpeg"})
    with pytest.raises(VideoError, match="no 'libx264' encoder"):
        write_video(tmp_path / "x.mp4", stamped_frames(2), 25, "h264")
    assert not (tmp_path / "x.mp4").exists()
    with pytest.raises(VideoError, match="unknown codec"):
        write_video(tmp_path / "x.avi", stamped_frames(2), 25, "vp9")


def test_reopen_serves_a_second_thread(clips):
    errors = []
    with open_video(clips["h264"]) as src:
        other = src.reopen()

        def worker():
            try:
                for i in range(299, 200, -7):
                    assert read_stamp(other.frame(i)) == i
            except Exception as err:  # pragma: no cover - reported below
                errors.append(err)
            finally:
                other.close()

        t = threading.Thread(target=worker)
        t.start()
        for i in range(0, 120, 3):
            assert read_stamp(src.frame(i)) == i
        t.join()
    assert errors == []


def test_cli_probe_and_frame(clips, tmp_path, capsys):
    assert cli.main(["probe", str(clips["h264"])]) == 0
    info = json.loads(capsys.readouterr().out)
    fields = info.pop("fields")
    assert fields["frames_examined"] == 100 and not fields["line_doubled"] and not fields["interlaced"]
    # the stamp is a binary counter: its lowest bit flips every frame, a true cycle of change
    assert fields["parity_period"] in (2, 4) and fields["kind"] == "progressive, with a frame-parity cycle"
    assert "sync" in fields["note"]
    assert info == {"path": str(clips["h264"]), "source": "video", "frames": N, "fps": 25.0,
                    "width": 320, "height": 240, "codec": "h264", "duration_s": 12.0, "vfr": False,
                    "duplicated": [], "dropped": [], "metadata_frames": N, "repeated_images": []}
    assert cli.main(["probe", str(clips["h264"]), "--no-fields", "--compact"]) == 0
    assert "fields" not in json.loads(capsys.readouterr().out)
    out = tmp_path / "out" / "f123.png"
    assert cli.main(["frame", str(clips["h264"]), "123", "--out", str(out)]) == 0
    assert "frame 123" in capsys.readouterr().out
    assert read_stamp(cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)) == 123
    assert [p.name for p in out.parent.iterdir()] == ["f123.png"]  # no temporary left behind
    assert cli.main(["frame", str(clips["mjpg"]), "300", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "frame 300 is outside 0..299" in err
    assert cli.main(["frame", str(clips["mjpg"]), "1", "--out", str(tmp_path / "f.bmp")]) == 2


def test_video_module_imports_no_qt():
    code = ("import sys, app.core.video.source, app.cli.cmd_probe, app.cli.cmd_frame; "
            "sys.exit(any(m.split('.')[0] in ('PySide6', 'PyQt5', 'PyQt6', 'shiboken6') for m in sys.modules))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
