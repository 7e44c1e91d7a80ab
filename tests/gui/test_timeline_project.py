"""The common timeline and the study record (study.json) — no Qt needed."""
from __future__ import annotations

import json
import shutil

import pytest

from app.core.formats.study_file import STUDY_FILE
from app.core.sync.timeline import Timeline, time_code
from app.workbench.project import Project
from app.workbench.project_errors import NewerSchemaError, ProjectError
from app.workbench.project_import import open_project


# --------------------------------------------------------------------------- timeline
def test_timeline_maps_through_offsets_with_explicit_outside():
    tl = Timeline([117, 115], [0, 3], fps=30.0, every=5)
    assert (tl.first, tl.last, len(tl)) == (-3, 116, 120)
    assert tl.own_frame(0, 10) == 10 and tl.own_frame(1, 10) == 13
    assert tl.own_frame(0, -1) is None and tl.own_frame(1, -1) == 2       # camera 2 started 3 frames earlier
    assert tl.own_frame(1, 112) is None and tl.own_frame(0, 112) == 112   # and stopped earlier
    at = tl.at(-2)
    assert not at[0].inside and at[0].time_s is None and at[1].frame == 1
    assert tl.common_frame(1, 13) == 10
    assert tl.clamp(-50) == -3 and tl.clamp(500) == 116
    assert tl.paired(0) and not tl.paired(-1)


def test_timeline_pairs_cameras_at_other_frame_rates():
    """Camera 2 at twice camera 1's rate (ratio 2), then at half of it (ratio 0.5)."""
    import numpy as np

    from app.core.sync.timeline import own_frames

    fast = Timeline([100, 205], [0, 4], fps=30.0, ratios=[1, 2])
    assert fast.ratios == [1.0, 2.0] and fast.ratio(1) == 2.0
    assert (fast.first, fast.last) == (-2, 100)                  # ceil(-4/2), floor((204-4)/2)
    assert fast.own_frame(0, 10) == 10 and fast.own_frame(1, 10) == 24
    assert fast.own_frame(1, -2) == 0 and fast.own_frame(1, -3) is None and fast.own_frame(0, -1) is None
    assert fast.own_frame(1, 100) == 204 and fast.own_frame(0, 100) is None
    assert fast.common_frame(1, 24) == 10 and isinstance(fast.common_frame(1, 24), int)
    assert fast.common_frame(1, 25) == 11 and fast.common_frame(1, 23) == 10   # between: the nearest
    assert fast.paired(10) and not fast.paired(100)
    assert abs(fast.at(10)[1].time_s - 24 / 60.0) < 1e-12          # camera 2's own rate for time codes

    slow = Timeline([100, 52], [0, 3], fps=30.0, ratios=[1.0, 0.5])
    assert (slow.first, slow.last) == (-6, 99)                   # ceil(-3/0.5), camera 1's last
    assert slow.span(1) == (-6, 96)
    assert slow.own_frame(1, 10) == 8 and slow.common_frame(1, 8) == 10
    assert slow.own_frame(1, 11) is None and not slow.at(11)[1].inside    # between two camera-2 frames
    assert slow.paired(10) and not slow.paired(11)
    assert slow.own_frame(1, -6) == 0 and slow.own_frame(1, -8) is None
    assert slow.own_frame(1, 96) == 51 and slow.own_frame(1, 98) is None  # past camera 2's last frame
    assert np.array_equal(own_frames([10, 11, 12, 98], 0.5, 3, 52), [8, -1, 9, -1])
    assert np.array_equal(own_frames([-3, 0, 10], 2, 4), [-1, 4, 24])

    one = Timeline([117, 115], [0, 3], ratios=[1, 1])               # all 1: exactly the one-to-one timeline
    assert one.ratios is None
    assert (one.first, one.last, one.own_frame(1, 10), one.common_frame(1, 13)) == (-3, 116, 13, 10)


def test_time_code():
    assert time_code(None) == "—"
    assert time_code(2.0) == "00:02.000"
    assert time_code(75.5) == "01:15.500"
    assert time_code(-0.1) == "-00:00.100"


# --------------------------------------------------------------------------- project
def test_study_becomes_a_project_and_round_trips(study):
    p = open_project(study)
    t = p.trial("S01/drinking/1")
    assert [v.path for v in t.videos] == ["raw/S01/drinking/1/camera1.avi", "raw/S01/drinking/1/camera2.avi"]
    assert t.offsets == [0, 3] and t.seeds == "raw/S01/drinking/1/seeds.csv" and t.sync_frame == 18
    assert t.state.calibrated and t.state.synced and t.state.tracked and t.state.reconstructed
    assert all(v.size for v in t.videos)
    t.marks["start"] = 30
    path = p.save()
    assert path == study / STUDY_FILE
    q = Project.load(study)
    assert q.to_dict() == p.to_dict()
    assert open_project(study).to_dict() == p.to_dict()     # the record as saved is what opens now


def test_frame_ratios_are_kept_in_the_record_only_when_not_one(study):
    p = open_project(study)
    t = p.trial("S01/drinking/1")
    assert t.ratios is None and "ratios" not in t.to_dict()       # one-to-one records are unchanged
    t.ratios = [1.0, 2.0]
    p.save()
    saved = json.loads((study / STUDY_FILE).read_text())["trials"][0]
    assert saved["ratios"] == [1.0, 2.0]
    assert Project.load(study).trial("S01/drinking/1").ratios == [1.0, 2.0]


def test_save_keeps_rotating_backups_and_is_atomic(study):
    p = open_project(study)
    for k in range(5):
        p.name = f"v{k}"
        p.save()
    names = sorted(x.name for x in study.iterdir() if x.name.startswith(STUDY_FILE))
    assert names == [STUDY_FILE, STUDY_FILE + ".bak1", STUDY_FILE + ".bak2", STUDY_FILE + ".bak3"]
    assert json.loads((study / (STUDY_FILE + ".bak1")).read_text())["name"] == "v3"
    assert not [x for x in study.iterdir() if x.name.endswith(".tmp")]


def test_newer_schema_is_refused_and_never_overwritten(study):
    p = open_project(study)
    p.save()
    d = json.loads((study / STUDY_FILE).read_text())
    d["schema_version"] = 99
    text = json.dumps(d)
    (study / STUDY_FILE).write_text(text)
    with pytest.raises(NewerSchemaError, match="newer armcap"):
        Project.load(study)
    with pytest.raises(NewerSchemaError, match="not overwritten"):
        p.save()                                             # an older project object saving over it
    assert (study / STUDY_FILE).read_text() == text


def test_truncated_record_says_so(study):
    p = open_project(study)
    p.save()
    p.save()
    full = (study / STUDY_FILE).read_text()
    (study / STUDY_FILE).write_text(full[: len(full) // 2])
    with pytest.raises(ProjectError) as e:
        Project.load(study)
    msg = str(e.value)
    assert "damaged" in msg and "truncated" in msg and "line" in msg and "bak1" in msg


def test_moved_videos_are_relinked_once_and_sizes_checked(study, tmp_path):
    p = open_project(study)
    p.save()
    moved = tmp_path / "elsewhere"
    shutil.move(str(study / "raw"), str(moved))
    asked = []

    def relink(tid, cam, expected):
        asked.append((tid, cam, expected.name))
        return moved / "S01" / "drinking" / "1" / expected.name

    q = Project.load(study)
    problems, changed = q.check_videos(relink)
    assert changed and not problems
    assert asked == [("S01/drinking/1", 0, "camera1.avi")]     # camera 2 found through the same move
    assert q.trials[0].videos[1].resolve(q.root) == moved / "S01" / "drinking" / "1" / "camera2.avi"
    # a changed file is reported, not silently accepted
    vid = moved / "S01" / "drinking" / "1" / "camera2.avi"
    vid.write_bytes(vid.read_bytes() + b"\0")
    problems, _ = q.check_videos()
    assert [pr.reason for pr in problems] == ["size"]


def test_save_as_rebases_relative_paths(study, tmp_path):
    p = open_project(study)
    p.save(tmp_path / "copy")
    q = Project.load(tmp_path / "copy")
    assert q.trials[0].videos[0].resolve(q.root).resolve() == (study / "raw/S01/drinking/1/camera1.avi").resolve()
    assert q.path(q.trials[0].results).resolve() == (study / "results/S01/drinking/1").resolve()
