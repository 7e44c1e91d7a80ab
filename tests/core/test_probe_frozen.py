"""``armcap probe`` reports a camera that froze: a rendered take of the synthetic arm (bright
markers, sensor noise) whose frames 10-12 show frame 9's image again, in MJPG and in H.264, is
reported as that one run with its frame numbers, in the words the pipeline's refusal of a frozen
camera uses; the take as rendered reports none."""
from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.core.video.frozen import repeat_runs, repeat_text

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="module")
def frames():
    from app.core.synthetic.arm import Subject, markers_from_angles
    from app.core.synthetic.cameras import thesis_cameras
    from app.core.synthetic.motions import task_motion
    from tests.gui.make_trial import draw_frame

    s = Subject()
    P = markers_from_angles(s, task_motion("drinking", s, rng=np.random.default_rng(0)))[:30]
    cam, rng = thesis_cameras()[0], np.random.default_rng(1)
    return [draw_frame(cam, p, rng) for p in P]


@pytest.mark.parametrize("codec,suffix", [("mjpeg", ".avi"), ("h264", ".mp4")])
def test_the_probe_names_the_frames_a_frozen_camera_repeated(frames, tmp_path, capsys, codec, suffix):
    from app.core.video.writer import write_video

    frozen = tmp_path / f"frozen{suffix}"
    write_video(frozen, frames[:10] + [frames[9]] * 3 + frames[13:], 30.0, codec=codec)
    assert main(["probe", str(frozen), "--no-fields", "--compact"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 30 and info["duplicated"] == [] and info["dropped"] == []   # time stamps go on
    assert info["repeated_images"] == [{"first": 10, "last": 12, "frames": 3, "repeats_frame": 9}]
    assert info["repeated_images_note"].startswith("frame(s) 10-12 repeat frame 9's image")
    whole = tmp_path / f"whole{suffix}"
    write_video(whole, frames, 30.0, codec=codec)
    assert main(["probe", str(whole), "--no-fields", "--compact", "--decode"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["repeated_images"] == [] and "repeated_images_note" not in info and info["undecodable"] == []
    # a demux-only look skips the decoding: the counts stay, the repeat check is not claimed
    assert main(["probe", str(frozen), "--no-fields", "--compact", "--no-repeats"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["frames"] == 30 and "repeated_images" not in info


def test_the_pipeline_refusal_says_a_freeze_in_the_probes_words():
    from app.core.errors import ArmcapError
    from app.core.pipeline.preflight import check_frozen_cameras

    assert repeat_runs([False, True, True, False, True], [5, 6, 7, 8, 9]) == [(6, 7), (9, 9)]
    rng = np.random.default_rng(0)
    uv = rng.normal(300, 40, (2, 12, 7, 2))
    uv[1, 5:8] = uv[1, 4]                             # camera 2's own frames 5..7 show frame 4's markers
    with pytest.raises(ArmcapError, match=re.escape(f"camera 2 froze: its {repeat_text(5, 7)}")):
        check_frozen_cameras(uv, np.tile(np.arange(12), (2, 1)))
