"""One record, one rule, on the fixture trial (camera 2 three frames early, processed):

* the views pair the frames by the trial folder's own trial.json, not by a stale study entry;
* a trial whose folder holds label edits saved in the window is not replaced unasked:
  ``armcap study process`` refuses it by name (the other trials still process) unless
  ``--force``, ``armcap process --out`` over it refuses in one line (exit 2) unless ``--force``,
  and the window's question is asked by the same rule (:mod:`app.core.formats.saved_edits`)."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from app.cli import main
from app.core.ident import labels as L

pytestmark = pytest.mark.gui
OFFSET = 3                          # the fixture's camera-2 offset (its trial.json)
FILES = ("points3d.csv", "angles.csv", "camera1_tracks.csv", "camera2_tracks.csv", "trial.json")


def _stale(root):
    """The study with its entry's offsets forgotten (camera 2 said to start with camera 1)."""
    from app.workbench.project_import import open_project
    p = open_project(root)
    e = p.trials[0]
    e.offsets, e.ratios, e.offset_mode = [0, 0], None, "manual"
    p.save()
    return open_project(root)


def test_the_views_pair_frames_by_the_trials_own_record(study):
    from app.workbench.trial_data import load_trial, trial_pairing

    p = _stale(study)
    e = p.trials[0]
    assert e.offsets == [0, 0]
    folder = p.path(e.results)
    assert json.loads((folder / "trial.json").read_text())["offsets"] == [0, OFFSET]
    assert trial_pairing(folder, 2) == ([0, OFFSET], None)
    t = load_trial(p, e)
    try:
        assert t.timeline.offsets == [0, OFFSET]
        for f in (0, 40, 100):                                   # camera 2's picture of camera-1 frame f
            assert t.timeline.own_frame(1, f) == f + OFFSET
        assert all(tr.offset == off for tr, off in zip(t.results.tracks, (0, OFFSET)))
        # the tracks' own frames meet the 3-D sample of the same instant
        j = t.results.sample(40)
        uv2 = t.results.tracks[1].at(t.timeline.own_frame(1, 40))[0]
        assert np.isfinite(uv2).all() and np.isfinite(t.results.xyz[j]).all()
        assert any("processed with [0, 3]" in x for x in t.problems), t.problems
    finally:
        t.close()
    (folder / "trial.json").write_text(json.dumps({k: v for k, v in json.loads((folder / "trial.json").read_text())
                                                   .items() if k not in ("offsets", "ratios")}))
    assert trial_pairing(folder, 2) == ([0, OFFSET], None)        # no offsets in trial.json: sync.json's


def _save_an_edit(root):
    """Delete one marker of camera 2 in one frame in the label session and save it (File ▸ Save)."""
    from app.workbench.label_session import TrialLabels
    from app.workbench.project_import import open_project
    from app.workbench.trial_data import load_trial

    p = open_project(root)
    s = TrialLabels(load_trial(p, p.trials[0]))
    st = s.store.labels(1)
    s.store.set_labels(1, L.delete_marker(st, st.sample_of(40 + OFFSET), 2))
    assert s.save() == [s.folder]
    return s.folder


def _files(folder):
    return {n: (folder / n).read_bytes() for n in FILES}


def test_study_process_refuses_a_trial_with_saved_edits_unless_force(study, capsys, tmp_path):
    from app.widgets.labelling_tools import saved_edits as window_rule
    from app.workbench.project_import import open_project

    folder = _save_an_edit(study)
    edited = json.loads((folder / "trial.json").read_text())["edited"]
    assert edited["edited_points"] == 1
    p = open_project(study)
    assert window_rule(p, p.trials) == [("S01/drinking/1", 1)]          # the window asks by the same rule
    before = _files(folder)
    code = main(["study", "process", str(study)])
    cap = capsys.readouterr()
    assert code == 2, cap.out + cap.err                                 # its only trial refused
    line = [x for x in cap.err.splitlines() if x.startswith("failed: S01/drinking/1")]
    assert len(line) == 1 and "label edits saved in the window (1 point(s)" in line[0] and "--force" in line[0]
    assert "Traceback" not in cap.err and _files(folder) == before      # nothing replaced
    # armcap process --out over the same folder: one line, exit 2, nothing written
    raw, cal = study / "raw" / "S01" / "drinking" / "1", study / "raw" / "calibration"
    argv = ["process", "--calibration", str(cal / "camera1.json"), str(cal / "camera2.json"),
            "--video", str(raw / "camera1.avi"), str(raw / "camera2.avi"), "--seeds", str(raw / "seeds.csv"),
            "--offset", str(OFFSET), "--out", str(folder)]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "label edits saved in the window" in err and "--force" in err, err
    assert _files(folder) == before
    # --force: processed again from the seeds, the edit replaced
    assert main(["study", "process", str(study), "--force"]) == 0, capsys.readouterr().err
    capsys.readouterr()
    assert "edited" not in json.loads((folder / "trial.json").read_text())
    assert window_rule(open_project(study), p.trials) == []
    _save_an_edit(study)
    assert main([*argv, "--force"]) == 0
    assert "edited" not in json.loads((folder / "trial.json").read_text())
