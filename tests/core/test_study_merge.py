"""A model of the study held for a while (the window's) saves only its own changes into the record as
it is then: what ``armcap study add``, ``study calibrate`` or ``study process`` changed meanwhile is
kept; a value changed both ways is written as the saving model's, and named."""
from __future__ import annotations

import copy
import json
import random

import pytest

from app.cli import main
from app.core.formats import study_merge as sm
from app.core.formats.study_file import STUDY_FILE
from app.workbench.project import Project, Session, TrialEntry, VideoRef
from app.workbench.study_ops import new_study


def _entry(tid: str, **kw) -> TrialEntry:
    s, t, n = tid.split("/")
    return TrialEntry(tid, s, t, n, videos=[VideoRef(f"raw/{tid}/camera1.avi", 100, 30, "aa"),
                                            VideoRef(f"raw/{tid}/camera2.avi", 100, 32, "bb")], **kw)


@pytest.fixture
def study(tmp_path):
    """A saved study of two trials and a session calibrated for camera 1."""
    p = new_study(tmp_path / "lab")
    p.add_trial(_entry("S01/drinking/1", session="day1"))
    p.add_trial(_entry("S01/fork/1", session="day1"))
    p.sessions["day1"] = Session("day1", "2026-01-05", ["calibration/day1/camera1.json", None],
                                 [[640, 480], None], [None, None], ["raw/day1/c1.png", None])
    p.save()
    return p.root


def _record(root) -> dict:
    return json.loads((root / STUDY_FILE).read_text(encoding="utf-8"))


def test_the_change_set_is_only_what_this_model_changed(study):
    win = Project.load(study)
    assert win.changes() == []
    win.trial("S01/drinking/1").offsets = [0, 5]
    win.trial("S01/drinking/1").marks["start"] = 12
    win.trial("S01/fork/1").state.reconstructed = True         # derived from the files: nobody's change
    win.subjects.append("S02")
    assert sorted(c.path for c in win.changes()) == [("subjects", "S02"),
                                                    ("trials", "S01/drinking/1", "marks", "start"),
                                                    ("trials", "S01/drinking/1", "offsets", 1)]


def test_a_trial_and_a_calibration_added_elsewhere_are_kept_with_this_window_s_changes(study):
    win, cmd = Project.load(study), Project.load(study)
    cmd.add_trial(_entry("S02/spoon/1"))                           # armcap study add
    cmd.sessions["day1"].calibrations[1] = "calibration/day1/camera2.json"     # armcap study calibrate, camera 2
    cmd.sessions["day1"].image_sizes[1] = [800, 600]
    cmd.save()
    shown = win.trial("S01/drinking/1")
    shown.marks["end"] = 88                                        # the operator's own change
    win.sessions["day1"].date = "2026-01-06"
    win.save()
    rec = _record(study)
    assert [t["id"] for t in rec["trials"]] == ["S01/drinking/1", "S01/fork/1", "S02/spoon/1"]
    assert rec["trials"][0]["marks"] == {"start": None, "end": 88}
    assert rec["subjects"] == ["S01", "S02"]
    assert rec["sessions"]["day1"]["calibrations"] == ["calibration/day1/camera1.json",
                                                       "calibration/day1/camera2.json"]
    assert rec["sessions"]["day1"]["image_sizes"] == [[640, 480], [800, 600]]
    assert rec["sessions"]["day1"]["date"] == "2026-01-06"
    # the window's model is the merged record, its entries the same objects
    assert win.trial("S01/drinking/1") is shown and [t.id for t in win.trials][-1] == "S02/spoon/1"
    assert win.sessions["day1"].calibrations[1] == "calibration/day1/camera2.json"
    assert win.last_merge.conflicts == []
    assert win.last_merge.elsewhere == ["trial S02/spoon/1 added", "session day1 changed (calibrations, image_sizes)",
                                        "subject S02 added"]
    assert Project.load(study).to_dict() == win.to_dict()


def test_results_processed_elsewhere_are_kept_and_the_state_comes_from_the_files(study):
    win, cmd = Project.load(study), Project.load(study)
    e = cmd.trial("S01/fork/1")                                    # what study process writes (save_results)
    res = study / "results" / "S01" / "fork" / "1"
    res.mkdir(parents=True)
    for name in ("trial.json", "points3d.csv", "angles.csv"):
        (res / name).write_text("{}" if name.endswith(".json") else "frame\n")
    e.results, e.offsets = "results/S01/fork/1", [0, 4]
    cmd.save()
    win.trial("S01/fork/1").marks["start"] = 3
    assert not win.trial("S01/fork/1").state.reconstructed
    win.save()
    t = {x["id"]: x for x in _record(study)["trials"]}["S01/fork/1"]
    assert t["results"] == "results/S01/fork/1" and t["offsets"] == [0, 4] and t["marks"]["start"] == 3
    assert t["state"]["reconstructed"] and win.trial("S01/fork/1").state.reconstructed


def test_a_value_changed_both_ways_is_this_window_s_and_named_the_other_kept_in_the_backup(study):
    win, cmd = Project.load(study), Project.load(study)
    cmd.trial("S01/drinking/1").offsets = [0, 7]
    cmd.trial("S01/drinking/1").every = 2                          # changed only elsewhere: kept
    cmd.save()
    win.trial("S01/drinking/1").offsets = [0, 5]
    win.save()
    t = _record(study)["trials"][0]
    assert t["offsets"] == [0, 5] and t["every"] == 2
    assert [(c.path, c.elsewhere, c.kept) for c in win.last_merge.conflicts] == [
        (("trials", "S01/drinking/1", "offsets", 1), 7, 5)]
    assert "trial S01/drinking/1 offsets[1] = 5 (not 7, set elsewhere)" in win.last_merge.line()
    bak = json.loads((study / f"{STUDY_FILE}.bak1").read_text())
    assert bak["trials"][0]["offsets"] == [0, 7]                   # the other value is not lost


def test_removals_both_ways(study):
    win, cmd = Project.load(study), Project.load(study)
    cmd.trial("S01/fork/1").every = 3                              # changed elsewhere ...
    cmd.trials.remove(cmd.trial("S01/drinking/1"))                 # ... and removed elsewhere
    cmd.save()
    win.trials.remove(win.trial("S01/fork/1"))                     # removed here: removed, said as a conflict
    win.trial("S01/drinking/1").marks["start"] = 9                 # changed here: the window's entry comes back
    win.save()
    rec = _record(study)
    assert [t["id"] for t in rec["trials"]] == ["S01/drinking/1"]
    assert rec["trials"][0]["marks"]["start"] == 9
    assert {c.path for c in win.last_merge.conflicts} == {("trials", "S01/fork/1"), ("trials", "S01/drinking/1")}


def test_nothing_changed_anywhere_writes_the_record_as_it_was(study):
    before = _record(study)
    win = Project.load(study)
    win.save()
    after = _record(study)
    assert {k: v for k, v in after.items() if k != "saved"} == {k: v for k, v in before.items() if k != "saved"}
    assert win.last_merge is not None and win.last_merge.line() == ""


def test_save_as_another_folder_writes_the_whole_study(study, tmp_path):
    win = Project.load(study)
    win.save(tmp_path / "copy")
    assert win.last_merge is None
    assert [t["id"] for t in _record(tmp_path / "copy")["trials"]] == ["S01/drinking/1", "S01/fork/1"]


def test_a_study_add_on_the_command_line_while_a_model_holds_the_study(study, capsys, tmp_path):
    """``armcap study add`` itself (its videos real files), then the held model's save."""
    from app.core.video.writer import write_video
    import numpy as np
    vids = []
    for c, n in ((1, 12), (2, 12)):
        vids.append(tmp_path / f"take_cam{c}.avi")
        write_video(vids[-1], (np.full((48, 64), 30 * c, np.uint8) for _ in range(n)), 25.0, codec="mjpeg")
    win = Project.load(study)
    assert main(["study", "add", str(study), "--subject", "S03", "--task", "drinking", "--video", *map(str, vids)]) == 0
    assert "added S03/drinking/1" in capsys.readouterr().out
    win.trial("S01/fork/1").ruler_mm = 110.0
    win.save()
    by_id = {t["id"]: t for t in _record(study)["trials"]}
    assert set(by_id) == {"S01/drinking/1", "S01/fork/1", "S03/drinking/1"}
    assert by_id["S01/fork/1"]["ruler_mm"] == 110.0 and by_id["S03/drinking/1"]["videos"][0]["frames"] == 12


# --------------------------------------------------------------------------- the merge on drawn records
FIELDS = {"offsets": lambda r: [0, r.randint(-9, 9)], "every": lambda r: r.randint(1, 5),
          "marks": lambda r: {"start": r.randint(0, 50), "end": r.randint(51, 99)},
          "ruler_mm": lambda r: float(r.randint(80, 140)), "seeds": lambda r: f"raw/s{r.randint(0, 99)}.csv",
          "results": lambda r: f"results/r{r.randint(0, 99)}", "standard": lambda r: f"S0{r.randint(1, 9)}/standard/1"}


@pytest.mark.parametrize("seed", range(6))
def test_changes_made_on_each_side_to_different_values_all_arrive(seed):
    """Records drawn with a seed: each side changes its own fields of some trials, adds and removes
    trials and subjects; the merge is the base with both sides' changes, no conflict."""
    r = random.Random(seed)
    n = r.randint(3, 9)
    base_p = Project(name="drawn")
    for k in range(n):
        base_p.add_trial(_entry(f"S{k % 3 + 1:02d}/drinking/{k + 1}"))
    base = base_p.to_dict()
    mine, theirs, want = copy.deepcopy(base), copy.deepcopy(base), copy.deepcopy(base)
    fields = list(FIELDS)
    for k in range(n):
        r.shuffle(fields)
        for side, keys in ((mine, fields[:2]), (theirs, fields[2:4])):     # disjoint fields per side
            for key in keys:
                v = FIELDS[key](r)
                side["trials"][k][key] = v
                want["trials"][k][key] = v
    added = {"mine": _entry("S09/fork/1").to_dict(), "theirs": _entry("S08/fork/1").to_dict()}
    mine["trials"].append(added["mine"])
    theirs["trials"].append(added["theirs"])
    gone = r.randrange(n)
    mine["trials"].pop(gone)                                          # removed here, untouched elsewhere
    del theirs["trials"][gone]["marks"], want["trials"][gone]          # (its marks dropped elsewhere: a conflict)
    want["trials"] += [added["theirs"], added["mine"]]
    for side, s in ((mine, "S09"), (theirs, "S08")):
        side["subjects"] = side["subjects"] + [s]
    merged, m = sm.merge(base, mine, theirs)
    key = lambda rec: {t["id"]: t for t in rec["trials"]}                                    # noqa: E731
    assert key(merged) == key(want)
    assert [t["id"] for t in merged["trials"]] == [t["id"] for t in want["trials"]]
    assert merged["subjects"] == base["subjects"] + ["S08", "S09"]
    assert [c.path for c in m.conflicts] == [("trials", want_id := base["trials"][gone]["id"])]
    said = next(line for line in m.elsewhere if line.startswith(f"trial {want_id} changed ("))
    assert "marks" in said and "trial S08/fork/1 added" in m.elsewhere and "subject S08 added" in m.elsewhere
