"""Process ▸ Process this trial on a trial without seeds (pytest-qt, offscreen), on a one-subject demo
study: the engine identifies the markers by the same function as ``armcap study process``
(:func:`app.workbench.study_process.entry_spec`) and processes the trial to the same files as with the
operator's seeds; where it is not sure nothing is processed and the guided labelling opens on the
trial with the proposal, the unsure markers named."""
from __future__ import annotations

import json
import shutil

import pytest

from tests.gui.conftest import open_and_wait

pytestmark = pytest.mark.gui
TRIAL = "S01/drinking/1"


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    from app.core.pipeline.demo import process_demo
    from app.core.synthetic.demo import generate_demo
    root = tmp_path_factory.mktemp("demo_unlabelled")
    generate_demo(root, n_subjects=1)
    process_demo(root, root)
    return root


@pytest.fixture
def unlabelled(demo, tmp_path):
    """A copy of the demo whose drinking trial has neither seeds nor results (its folder keeps the
    calibrations the demo put there; its result files are moved aside, to compare with)."""
    from app.workbench.project_import import open_project
    dst = tmp_path / "demo"
    shutil.copytree(demo, dst)
    p = open_project(dst)
    e = p.trial(TRIAL)
    res = p.path(e.results)
    (tmp_path / "operator").mkdir()
    for f in res.glob("*.csv"):
        shutil.move(str(f), tmp_path / "operator" / f.name)
    (res / "trial.json").unlink()
    e.seeds = e.results = None
    p.refresh_state(e)
    p.save()
    return dst


def test_process_this_trial_identifies_a_trial_without_seeds_and_processes_it(qtbot, window, unlabelled, tmp_path):
    open_and_wait(qtbot, window, unlabelled, TRIAL)
    with qtbot.waitSignal(window.processingFinished, timeout=120000) as sig:
        window.process_current()
    assert sig.args == [False] and not window.errors
    p = window.state.project
    e = p.trial(TRIAL)
    assert e.seeds and "labels" in e.seeds and p.path(e.seeds).is_file()      # the seeds found, the trial's now
    rec = json.loads((p.path(e.seeds).parent / "seeds.auto.json").read_text())
    assert rec["source"] == "auto" and rec["sure"]
    out = p.path(e.results)
    meta = json.loads((out / "trial.json").read_text())
    assert meta["identification"]["seeds"]["source"] == "auto"
    ref = tmp_path / "operator"                                             # processed with the operator's seeds
    names = sorted(f.name for f in ref.glob("*.csv"))
    assert "points3d.csv" in names and "angles.csv" in names
    for name in names:                      # the same bytes (a track file's first line names the video's path)
        a, b = ((x / name).read_text().splitlines() for x in (ref, out))
        assert (a[1:] if name.endswith("_tracks.csv") else a) == (b[1:] if name.endswith("_tracks.csv") else b), name
    assert window.state.results is not None and window.state.results.n_samples == len(meta["frames"])


def test_an_unsure_identification_processes_nothing_and_opens_the_guided_labelling(qtbot, window, unlabelled,
                                                                                   monkeypatch):
    from app.core.ident import auto
    from app.workbench.processing import run_jobs
    from app.workbench.project_import import open_project

    monkeypatch.setattr(auto, "MARGIN", 1e9)            # no runner-up is ever clearly costlier: unsure
    p = open_project(unlabelled)
    said = []
    run_jobs([(p, p.trial(TRIAL))], said.append, lambda: False)
    unsure = [m for m in said if m[0] == "unsure"]
    assert len(unsure) == 1 and not any(m[0] in ("done", "failed") for m in said)
    _, tid, why, offsets = unsure[0]
    assert tid == TRIAL and "not sure of markers" in why and "label them" in why
    assert offsets == [0, 7]                             # the demo trial's camera offset, found once
    assert p.trial(TRIAL).seeds is None and p.trial(TRIAL).results is None
    assert not (unlabelled / "results" / TRIAL / "trial.json").exists() and not (unlabelled / "labels").exists()

    open_and_wait(qtbot, window, unlabelled, TRIAL)
    window._proc_unsure(TRIAL, why, offsets)             # what the worker's message does in the window
    lab = window.labelling
    qtbot.waitUntil(lambda: lab.on and TRIAL in lab.proposals, timeout=30000)
    assert window.state.project.trial(TRIAL).offsets == [0, 7]
    assert window.state.trial.timeline.offsets[1] == 7
    assert lab.proposals[TRIAL].unsure                    # the proposal with its unsure markers, highlighted
    assert "not processed" in window.statusBar().currentMessage()
