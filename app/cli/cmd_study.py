"""armcap study — a study of your own recordings from the command line: new, add, calibrate,
process (on this machine or a Dask cluster), status.  The same functions as the workbench's
(:mod:`app.workbench.study_ops`), so the window and the command line give the same files."""
from __future__ import annotations

import signal
import sys

EPILOG = """\
a study, step by step:
  armcap study new lab --tasks standard drinking fork spoon
  armcap study calibrate lab --session day1 --camera 1 --image calib1.png --points frame.csv --guess guess1.csv
  armcap study calibrate lab --session day1 --camera 2 --video calib2.avi --frame 0 --points frame.csv --guess guess2.csv
  armcap study add lab --subject S01 --task standard --standard --video s1.avi s2.avi --session day1 --seeds std.csv
  armcap study add lab --subject S01 --task drinking --video d1.avi d2.avi --session day1 --seeds drink.csv
  armcap study status lab
  armcap study process lab --jobs 2
  armcap report lab --out lab/report
"""


def register(sub) -> None:
    p = sub.add_parser("study", help="a study of your own recordings: new, add, calibrate, process, status",
                       description="Build and process a study (a folder with its record, study.json) from the "
                       "command line, as the workbench does: the same model and the same engine, so processing "
                       "a trial here or in the window gives the same files.  Videos are referenced where they "
                       "lie, never copied.",
                       epilog=EPILOG, formatter_class=_Fmt)
    ss = p.add_subparsers(dest="study_command", metavar="STEP")
    p.set_defaults(func=lambda a: (p.print_help(), 0)[1])

    n = ss.add_parser("new", help="an empty study in a new folder", formatter_class=_Fmt,
                      description="Create DIR (if needed) with an empty study: no subjects, no trials, the task "
                      "list given (default: the thesis's standard position, drinking, fork and spoon).")
    n.add_argument("dir", metavar="DIR", help="the study folder (must not hold a project yet)")
    n.add_argument("--tasks", nargs="+", default=None, metavar="TASK",
                   help="the study's tasks (default: standard drinking fork spoon)")
    n.add_argument("--name", default=None, help="the study's name (default: the folder's)")
    n.set_defaults(func=run_new)

    a = ss.add_parser("add", help="add a trial: one video per camera", formatter_class=_Fmt,
                      description="Add a trial of a subject's task: one video per camera, in camera order, "
                      "referenced (not copied).  The subject is added when new, the trial numbered "
                      "automatically.  The videos are checked (they open, one frame rate, lengths one take can "
                      "have); a problem is printed and shown by 'study status', the trial is kept.")
    a.add_argument("dir", metavar="DIR", help="the study folder")
    a.add_argument("--subject", required=True, help="subject name, e.g. S01")
    a.add_argument("--task", default=None, help="one of the study's tasks (with --standard: 'standard')")
    a.add_argument("--video", nargs="+", required=True, metavar="V", help="the trial's videos, camera 1 first")
    a.add_argument("--standard", action="store_true",
                   help="the subject's standard-position take: its initial deviation is subtracted from the "
                        "subject's other trials")
    a.add_argument("--session", default=None, help="the recording session (its calibrations), e.g. day1")
    a.add_argument("--seeds", default=None, metavar="CSV",
                   help="labels of the markers: camera,frame,marker,u_px,v_px (each camera on its own frames)")
    a.add_argument("--trial", default=None, help="trial number (default: the next free one)")
    a.add_argument("--check", action="store_true",
                   help="a check of the tracker (e.g. an occlusion take), not a task: left out of the task tables")
    a.add_argument("--offset", type=int, nargs="+", default=None, metavar="N",
                   help="camera offsets by hand (camera 2 frame = camera 1 frame + N); default: found from "
                        "the videos when processed")
    a.set_defaults(func=run_add)

    c = ss.add_parser("calibrate", help="calibrate one camera of a session", formatter_class=_Fmt,
                      description="Calibrate one camera of a recording session from its calibration image or a "
                      "frame of its calibration video: the control markers are found near the rough positions "
                      "of --guess and the 11-parameter DLT solved.  Every trial of the session uses it.")
    c.add_argument("dir", metavar="DIR", help="the study folder")
    c.add_argument("--session", required=True, help="the session, e.g. day1 (created when new)")
    c.add_argument("--camera", type=int, required=True, metavar="N", help="camera number, from 1")
    src = c.add_mutually_exclusive_group(required=True)
    src.add_argument("--image", default=None, metavar="IMG", help="the calibration image (PNG, TIFF, JPEG)")
    src.add_argument("--video", default=None, metavar="V", help="a calibration video (see --frame)")
    c.add_argument("--frame", type=int, default=None, metavar="F", help="with --video: the frame to use (default 0)")
    c.add_argument("--points", default=None, metavar="CP.csv",
                   help="control points name,X,Y,Z mm (default: the study's, from an earlier calibrate)")
    c.add_argument("--guess", required=True, metavar="G.csv",
                   help="approximate pixels of each control point in this camera: name,u_px,v_px")
    c.add_argument("--date", type=iso_date, default=None, help="the session's date YYYY-MM-DD (default: the image's file date)")
    c.add_argument("--threshold", type=int, default=None, help="marker detection threshold 0-255 (default: Otsu)")
    c.set_defaults(func=run_calibrate)

    r = ss.add_parser("process", help="process the trials (this machine or a Dask cluster)", formatter_class=_Fmt,
                      description="Process every trial (or those named): detect, track, reconstruct, angles; "
                      "standard-position takes first.  A trial that fails is reported in one line and the others "
                      "still process.  Ctrl+C cancels the trials not started.  Exit 0: all processed; 1: some "
                      "failed or were cancelled; 2: bad input, or every trial failed.")
    r.add_argument("dir", metavar="DIR", help="the study folder (a project, or a study folder such as the demo's)")
    r.add_argument("--jobs", type=int, default=1, metavar="N",
                   help="trials processed at once on this machine (default 1; 0: one per core)")
    r.add_argument("--cluster", default=None, metavar="ADDRESS|local",
                   help="run the trials on a Dask distributed cluster: a scheduler address (tcp://host:8786; the "
                        "workers must see the videos and the study folder at the same paths), or 'local' for a "
                        "LocalCluster of 2 worker processes here.  Needs pip install 'armcap[cluster]'")
    r.add_argument("--trial", nargs="+", default=None, metavar="ID", help="only these trials (e.g. S01/drinking/1)")
    r.add_argument("--missing", action="store_true", help="only the trials without results")
    r.add_argument("--force", action="store_true",
                   help="process trials whose results hold label edits saved in the window too, replacing the "
                        "edits (without it such a trial is refused, named, and its edits kept)")
    r.set_defaults(func=run_process)

    s = ss.add_parser("status", help="what each trial lacks", formatter_class=_Fmt,
                      description="One line per trial (with [its session]): 'ok', or what it lacks (calibration, labels, processing) "
                      "and what is wrong (a video that will not open, cameras of different lengths or frame "
                      "rates, a calibration older than the trial or of another image size).  Checks of the "
                      "tracker are listed apart.  Exit 0: every trial ok; 1: something to do.")
    s.add_argument("dir", metavar="DIR", help="the study folder (a project, or a study folder such as the demo's)")
    s.set_defaults(func=run_status)


class _Fmt(__import__("argparse").RawDescriptionHelpFormatter):
    pass


def iso_date(text: str) -> str:
    """``--date``: a calendar date YYYY-MM-DD (checked while the options are read, before anything is written)."""
    import argparse
    import datetime
    try:
        return datetime.date.fromisoformat(text.strip()).isoformat()
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text}: not a date; give YYYY-MM-DD, e.g. 2026-03-14") from None


def _load(folder):
    """The study in ``folder`` (its record, study.json; an older folder is migrated on open)."""
    from app.workbench.project_import import open_project
    return open_project(folder)


def _changing(folder):
    """The study's lock for a step that reads, changes and writes its record (add, calibrate):
    another command's change is never overwritten with a stale copy."""
    from pathlib import Path

    from app.core.formats.study_file import study_lock
    folder = Path(folder)
    if not folder.is_dir():
        from app.core.errors import ArmcapError
        raise ArmcapError(f"{folder}: no such study folder (armcap study new {folder} makes one)")
    return study_lock(folder)


def run_new(args) -> int:
    from app.workbench.study_ops import new_study
    p = new_study(args.dir, tasks=args.tasks, name=args.name)
    print(f"new study '{p.name}' in {p.root} (tasks: {', '.join(p.tasks)})")
    return 0


def run_add(args) -> int:
    from app.core.errors import ArmcapError
    from app.workbench.study_ops import add_trial, trial_status, video_facts, video_problems
    if not args.task and not args.standard:
        raise ArmcapError("give --task TASK (or --standard for the standard-position take)")
    with _changing(args.dir):
        p = _load(args.dir)
        e = add_trial(p, args.subject, args.task or "standard", args.video, standard=args.standard,
                      session=args.session, trial=args.trial, seeds=args.seeds, check=args.check,
                      offsets=[0, *args.offset] if args.offset and len(args.offset) == len(args.video) - 1
                      else args.offset)
        auto = None
        if args.seeds is None and all(c is not None for c in p.calibration_paths(e)):
            from app.workbench.auto_labels import label_trial
            try:                         # no labels given: the markers identified automatically
                auto = f"labels: identified automatically -> {label_trial(p, e)}"
            except ArmcapError as err:   # not sure: the trial stays unlabelled, the markers named
                auto = f"labels: not identified automatically ({err})"
        p.save()
    print(f"added {e.id} ({len(e.videos)} cameras{', session ' + e.session if e.session else ''}"
          f"{', a check' if e.check else ''})")
    if auto:
        print(f"  {auto}")
    for line in video_problems([video_facts(v.resolve(p.root)) for v in e.videos], e.ratios):
        print(f"warning: {e.id}: {line}", file=sys.stderr)
    lacks = [s for s in trial_status(p, e) if not s.startswith("camera ")]
    if lacks:
        print(f"  to do: {'; '.join(lacks)}")
    return 0


def run_calibrate(args) -> int:
    from app.workbench.study_ops import calibrate_session
    notes: list[str] = []
    with _changing(args.dir):
        p = _load(args.dir)
        out = calibrate_session(p, args.session, args.camera, args.image or args.video, args.points, args.guess,
                                frame=args.frame, date=args.date, notes=notes, threshold=args.threshold)
        p.save()
    for line in notes:
        print(line)
    used = [t.id for t in p.trials if t.session == args.session]
    print(f"written: {out} (session {args.session}, camera {args.camera}; used by {len(used)} trial(s))")
    return 0


def run_process(args) -> int:
    from app.core.errors import ArmcapError, Interrupted
    from app.core.study.batch import StopFlag, default_workers
    from app.workbench.study_process import process_trials
    p = _load(args.dir)
    entries = p.trials
    if args.trial:
        entries = [p.trial(t) for t in args.trial]
    if args.missing:
        entries = [e for e in entries if not p.processed(e)]          # from the files, as status says
    if args.jobs < 0:
        raise ArmcapError(f"--jobs {args.jobs}: give a number of trials at once (0: one per core)")
    jobs = args.jobs or default_workers()
    if not entries:
        print("nothing to process")
        return 0
    where = f"the Dask cluster {args.cluster}" if args.cluster else f"{jobs} job(s)"
    print(f"processing {len(entries)} trial(s) on {where}", flush=True)
    stop = StopFlag()

    def on_int(_sig, _frame):
        if stop():
            raise Interrupted
        stop.stop()
        print("stopping: the trials not started are cancelled (Ctrl+C again to quit now)", file=sys.stderr)
    old = signal.signal(signal.SIGINT, on_int)

    def progress(done, total, r):
        if r.error is not None:
            print(f"[{done}/{total}] {r.item}: failed: {r.error}", flush=True)
        elif r.cancelled:
            print(f"[{done}/{total}] {r.item}: cancelled", flush=True)
        else:
            v = r.value
            if v.get("stopped"):
                return
            warn = f" (warning: {v['warning']})" if v.get("warning") else ""
            print(f"[{done}/{total}] {r.item}: {v['samples']} samples, offsets {v['offsets']} ({v['sync']}) -> "
                  f"{v['results']} in {r.seconds:.1f} s{warn}", flush=True)
    try:
        results = process_trials(p, entries, jobs=jobs, cluster=args.cluster, progress=progress, should_stop=stop,
                                 force=args.force)
    finally:
        signal.signal(signal.SIGINT, old)
    ok = sum(r.ok for r in results)
    bad = [r for r in results if r.error is not None]
    can = [r for r in results if r.cancelled]
    print(f"{ok} processed, {len(bad)} failed, {len(can)} cancelled of {len(results)}")
    for r in bad:
        print(f"failed: {r.item}: {r.error}", file=sys.stderr)
    if bad and len(bad) == len(results):
        return 2                            # nothing processed: every trial refused
    return 0 if ok == len(results) else 1


def run_status(args) -> int:
    from app.workbench.study_ops import trial_status
    p = _load(args.dir)
    print(f"study '{p.name}': {len(p.subjects)} subject(s), tasks {', '.join(p.tasks)}; {len(p.trials)} trial(s)")
    for name, s in p.sessions.items():
        cams = ", ".join(f"camera {c + 1} {'calibrated' if cal else 'not calibrated'}"
                         for c, cal in enumerate(s.calibrations)) or "no camera calibrated"
        print(f"session {name}{' (' + s.date + ')' if s.date else ''}: {cams}")
    bad = 0
    width = max([len(t.id) + (len(t.session) + 3 if t.session else 0) for t in p.trials] + [8])
    for title, group in (("trials", p.task_trials()), ("checks of the tracker (not in the task tables)",
                                                       p.check_trials())):
        if not group:
            continue
        print(f"{title}:")
        for e in group:
            st = trial_status(p, e)
            bad += bool(st)
            name = f"{e.id} [{e.session}]" if e.session else e.id          # the session whose calibrations it uses
            print(f"  {name:<{width}}  {'; '.join(st) if st else 'ok'}")
    return 1 if bad else 0
