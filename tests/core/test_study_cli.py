"""``armcap study`` (issue 11 items 5, 6): the walk-through of the README on fresh recordings,
bad input as one line per trial, the help texts, and a Dask LocalCluster giving the same files
as one job."""
from __future__ import annotations

import filecmp
import shutil
import sys

import pytest

from app.cli import main
from tests.core.study_takes import make_calibration, make_take

SAME = ("points3d.csv", "angles.csv", "sync.json", "angles_corrected.csv")


def run(capsys, *argv) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    root = tmp_path_factory.mktemp("cli_lab")
    return {"root": root, "cal": make_calibration(root / "cal", seed=4),
            "std": make_take(root / "std", "standard", frames=20, offset=2, seed=5),
            "drink": make_take(root / "drink", "drinking", frames=20, offset=3, seed=6),
            "fork": make_take(root / "fork", "fork", frames=20, offset=6, seed=7),
            "spoon": make_take(root / "spoon", "spoon", frames=20, offset=4, seed=8)}


def _new_calibrated(capsys, d, lab):
    cal = lab["cal"]
    assert run(capsys, "study", "new", d)[0] == 0
    rc, out, _ = run(capsys, "study", "calibrate", d, "--session", "day1", "--camera", 1, "--image",
                     cal["images"][0], "--points", cal["points"], "--guess", cal["guesses"][0])
    assert rc == 0 and "camera1.json" in out
    rc, out, _ = run(capsys, "study", "calibrate", d, "--session", "day1", "--camera", 2, "--video",
                     cal["videos"][1], "--frame", 2, "--guess", cal["guesses"][1])
    assert rc == 0 and "camera2.json" in out


def _add(capsys, d, subject, take, *extra):
    return run(capsys, "study", "add", d, "--subject", subject, "--task", take["task"], "--video", *take["videos"],
               "--session", "day1", "--seeds", take["seeds"], *extra)


def test_help_texts(capsys):
    for step, words in (("new", ["--tasks"]), ("add", ["--standard", "--session", "--seeds", "--check"]),
                        ("calibrate", ["--image", "--video", "--frame", "--points", "--guess"]),
                        ("process", ["--jobs", "--cluster", "--trial", "Exit 0"]), ("status", ["Exit 0"])):
        with pytest.raises(SystemExit) as ex:
            main(["study", step, "--help"])
        out = capsys.readouterr().out
        assert ex.value.code == 0 and all(w in out for w in words), (step, out)
    with pytest.raises(SystemExit):
        main(["study", "--help"])
    assert "armcap study calibrate" in capsys.readouterr().out          # the walk-through example


def test_walk_through_and_bad_input(tmp_path, capsys, lab):
    d = tmp_path / "lab"
    _new_calibrated(capsys, d, lab)
    rc, out, _ = _add(capsys, d, "S01", lab["std"], "--standard")
    assert rc == 0 and "added S01/standard/1" in out
    assert _add(capsys, d, "S01", lab["drink"])[0] == 0
    broken = tmp_path / "broken.avi"
    broken.write_bytes(b"not a video at all" * 50)
    rc, out, err = run(capsys, "study", "add", d, "--subject", "S01", "--task", "fork", "--video",
                       lab["fork"]["videos"][0], broken, "--session", "day1", "--seeds", lab["fork"]["seeds"])
    assert rc == 0 and "warning: S01/fork/1: camera 2:" in err
    rc, out, _ = run(capsys, "study", "status", d)
    assert rc == 1 and "S01/drinking/1 [day1]  its standard-position take S01/standard/1 is not processed" in out
    assert "session day1 (" in out and "camera 1 calibrated, camera 2 calibrated" in out
    rc, out, err = run(capsys, "study", "process", d)
    assert rc == 1 and "2 processed, 1 failed, 0 cancelled of 3" in out
    assert err.count("\n") == 1 and err.startswith("failed: S01/fork/1: trial S01/fork/1: camera 2:")
    rc, out, _ = run(capsys, "study", "status", d)
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ")}
    assert lines["S01/standard/1"].endswith(" ok") and lines["S01/drinking/1"].endswith(" ok")
    assert "camera 2:" in lines["S01/fork/1"] and rc == 1
    rc, out, err = run(capsys, "study", "process", d, "--trial", "S01/fork/1")   # every trial asked fails
    assert rc == 2 and "0 processed, 1 failed, 0 cancelled of 1" in out and err.startswith("failed: S01/fork/1")
    # one clear line and exit 2 for a folder that is no study, never a traceback
    rc, _, err = run(capsys, "study", "status", tmp_path / "nothing")
    assert rc == 2 and err.count("\n") == 1 and "nothing: no such folder" in err


def test_cluster_without_dask_is_one_line(tmp_path, capsys, lab, monkeypatch):
    d = tmp_path / "lab"
    _new_calibrated(capsys, d, lab)
    _add(capsys, d, "S01", lab["drink"])
    monkeypatch.setitem(sys.modules, "distributed", None)            # as if not installed
    rc, _, err = run(capsys, "study", "process", d, "--cluster", "local")
    assert rc == 2 and err.count("\n") == 1 and "pip install 'armcap[cluster]'" in err


@pytest.mark.slow
def test_local_cluster_gives_the_files_of_one_job(tmp_path, capsys, lab):
    """12 trials (3 subjects: a standard take and three tasks each; tiny 12-frame takes, offsets
    given) on a Dask LocalCluster of two worker processes give byte for byte the files of --jobs 1."""
    pytest.importorskip("distributed")
    takes = {k: make_take(tmp_path / k, k, frames=12, offset=o, seed=o) for k, o in
             (("standard", 2), ("drinking", 3), ("fork", 6), ("spoon", 4))}
    d = tmp_path / "lab"
    _new_calibrated(capsys, d, lab)
    for s in ("S01", "S02", "S03"):
        for t in takes.values():
            assert _add(capsys, d, s, t, "--offset", t["offset"], *(["--standard"] if t["task"] == "standard"
                                                                   else []))[0] == 0
    rc, out, err = run(capsys, "study", "process", d, "--jobs", 1)
    assert rc == 0 and "12 processed, 0 failed" in out, out + err
    shutil.copytree(d / "results", tmp_path / "one_job")
    rc, out, err = run(capsys, "study", "process", d, "--cluster", "local")
    assert rc == 0 and "12 processed, 0 failed" in out and "Dask cluster local" in out, out + err
    n = 0
    for f in sorted((tmp_path / "one_job").rglob("*")):
        if f.name in SAME:
            other = d / "results" / f.relative_to(tmp_path / "one_job")
            assert filecmp.cmp(f, other, shallow=False), other
            n += 1
    assert n == 12 * 3 + 9                   # the 9 task trials have corrected angles too
    # an existing cluster, by its scheduler's address
    from distributed import LocalCluster
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rc, out, err = run(capsys, "study", "process", d, "--trial", "S02/fork/1", "--cluster",
                           cluster.scheduler_address)
    assert rc == 0 and "1 processed, 0 failed" in out, out + err
    for f in SAME:
        assert filecmp.cmp(tmp_path / "one_job" / "S02" / "fork" / "1" / f, d / "results" / "S02" / "fork" / "1" / f,
                           shallow=False), f
