"""armcap capture — record a take from two cameras (or two video files played as cameras) straight
into a study, without the window; ``--list`` lists the cameras found."""
from __future__ import annotations

import argparse
import os
import sys

EPILOG = """\
examples:
  armcap capture --list
  armcap capture --camera 0 1 --study lab --subject S01 --task drinking --seconds 5 --size 640x480 --fps 30
  armcap capture --simulate cam1.avi cam2.avi --study lab --subject S01 --task drinking --session day1
  armcap capture --camera 0 1 --study lab --session day1 --still --guess guess1.csv guess2.csv --points cp.csv \
      --reference-marker 612,488 598,470
  armcap capture --study lab --session day1 --reference-marker 612,488 598,470   # in the session's images
"""


def register(sub) -> None:
    p = sub.add_parser("capture", help="record a take from two cameras into a study (or --list the cameras)",
                       description="Record a take from two cameras into a study: each camera written by its own process "
                       "(FFV1 in MKV, lossless, or MJPG in AVI) with a side file of every frame's time "
                       "stamps; the frames a camera dropped are counted live and listed in the take.  Stop "
                       "(--seconds, the videos' end with --simulate, or Ctrl+C) adds the trial with its "
                       "videos, the camera offset (from the time stamps, confirmed by the hand jerk) and the "
                       "session's calibrations, and processes it when it can be (labels given with --seeds).",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    src = p.add_mutually_exclusive_group()
    src.add_argument("--camera", nargs="+", metavar="DEV", help="camera indices or device paths (0 1, /dev/video2)")
    src.add_argument("--simulate", nargs="+", metavar="VIDEO",
                     help="video files played as the cameras, each at its own frame rate, in real time")
    src.add_argument("--list", action="store_true", help="list the cameras found and exit")
    p.add_argument("--study", metavar="DIR", help="the study folder (armcap study new DIR)")
    p.add_argument("--subject", help="the subject, one of the study's (or --add-subject)")
    p.add_argument("--task", help="the task, one of the study's (or --add-task)")
    p.add_argument("--standard", action="store_true", help="the subject's standard-position take")
    p.add_argument("--session", default=None, help="the recording session (its calibrations), e.g. day1")
    p.add_argument("--trial", default=None, help="trial number (default: the next free one)")
    p.add_argument("--seconds", type=float, default=None, metavar="N",
                   help="record N seconds (default: until Ctrl+C, or the end of the --simulate videos)")
    p.add_argument("--size", default=None, metavar="WxH", help="the cameras' frame size, e.g. 1280x1024")
    p.add_argument("--fps", type=float, default=None, metavar="F", help="the cameras' frame rate")
    p.add_argument("--exposure", type=float, default=None, metavar="E", help="the cameras' exposure (backend units)")
    p.add_argument("--codec", choices=["ffv1", "mjpg"], default="ffv1",
                   help="ffv1: lossless FFV1 in MKV (default); mjpg: JPEG quality 95 in AVI (less CPU)")
    p.add_argument("--seeds", default=None, metavar="CSV", help="labels of the markers (camera,frame,marker,u_px,v_px)")
    p.add_argument("--no-process", action="store_true", help="do not process the trial at once")
    p.add_argument("--add-subject", action="store_true", help="add the subject when the study does not have it")
    p.add_argument("--add-task", action="store_true", help="add the task when the study does not have it")
    p.add_argument("--markers", type=int, default=7, metavar="N", help="markers expected in view (default 7)")
    p.add_argument("--threshold", type=int, default=None, metavar="T", help="blob threshold of the live check")
    p.add_argument("--still", action="store_true",
                   help="capture one frame of each camera as the session's calibration images (needs --session)")
    p.add_argument("--guess", nargs="+", default=None, metavar="CSV",
                   help="with --still: each camera's rough clicks on the control points, to calibrate at once")
    p.add_argument("--points", default=None, metavar="CP.csv", help="with --still: the control points (name,X,Y,Z)")
    p.add_argument("--reference-marker", nargs="+", default=None, metavar="U,V",
                   help="a marker fixed in the room: near which pixel of each camera's calibration image it is "
                   "(one U,V per camera); found there and stored in the session's calibrations, so that every "
                   "take's live check says when a camera was bumped.  With --still: in the stills; alone "
                   "(no --camera): in the session's calibration images")
    p.add_argument("--window", action="store_true", help="open the window's Capture mode with these cameras")
    p.add_argument("--screenshot", default=None, metavar="PNG", help="with --window: render it to a PNG and exit")
    p.set_defaults(func=run)


def parse_size(text: str | None):
    from app.core.errors import ArmcapError
    if text is None:
        return None
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise ArmcapError(f"--size '{text}': give WIDTHxHEIGHT, e.g. 1280x1024") from None
    if w <= 0 or h <= 0:
        raise ArmcapError(f"--size '{text}': width and height must be positive")
    return w, h


def parse_pixels(texts, option: str = "--reference-marker"):
    """``["612,488", "598,470"]`` → ``[(612.0, 488.0), (598.0, 470.0)]``."""
    import math

    from app.core.errors import ArmcapError
    out = []
    for t in texts:
        try:
            u, v = (float(x) for x in str(t).split(","))
        except ValueError:
            raise ArmcapError(f"{option} '{t}': give U,V pixels for each camera, e.g. 612,488 598,470") from None
        if not (math.isfinite(u) and math.isfinite(v)) or u < 0 or v < 0:
            raise ArmcapError(f"{option} '{t}': pixels are finite and not negative (u = column, v = row)")
        out.append((u, v))
    return out


def open_sources(args):
    """The cameras named, opened (refusals: one line each), or the simulated ones."""
    from app.core.capture.opencv_camera import OpenCVCamera, device_key, parse_device
    from app.core.capture.simulated import SimulatedCamera
    from app.workbench.capture_session import check_distinct
    if args.simulate:
        names = list(args.simulate)
        check_distinct(names, [os.path.realpath(n) for n in names])
        sources = [SimulatedCamera(n) for n in names]
    else:
        names = list(args.camera)
        check_distinct(names, [device_key(parse_device(n)) for n in names])
        size = parse_size(args.size)
        sources = [OpenCVCamera(parse_device(n), size=size, fps=args.fps, exposure=args.exposure) for n in names]
    opened = []
    try:
        for s in sources:
            s.open()
            opened.append(s)
    except BaseException:
        for s in opened:
            s.close()
        raise
    return sources


def run(args) -> int:
    from app.core.errors import ArmcapError
    if args.list:
        from app.core.capture.opencv_camera import list_cameras
        found = list_cameras()
        if not found:
            print("no cameras found (none that OpenCV opens and that gives a frame); plug one in, or record two "
                  "video files as cameras with --simulate V1 V2")
            return 0
        for c in found:
            print(f"{c['device']}: {c['width']}x{c['height']} at {c['fps']:g} frames/s ({c['backend']})")
        return 0
    if not (args.camera or args.simulate or args.reference_marker):
        raise ArmcapError("give --camera DEV DEV, --simulate V1 V2 or --list (or --reference-marker with --session)")
    if not args.study:
        raise ArmcapError("give --study DIR (the study the take goes into)")
    near = parse_pixels(args.reference_marker) if args.reference_marker else None
    if near is not None and (args.camera or args.simulate) and not args.still:
        raise ArmcapError("--reference-marker is stored with the session's calibrations: give it with --still, "
                          "or alone with --session (found in the session's calibration images)")
    if args.seconds is not None and not args.seconds > 0:
        raise ArmcapError(f"--seconds {args.seconds:g}: give a positive number of seconds")
    from app.workbench.project_import import open_project
    project = open_project(args.study)
    if near is not None and not args.still:
        if not args.session:
            raise ArmcapError("--reference-marker: give --session NAME (it is stored with that session's calibrations)")
        from app.workbench.capture_session import set_reference_markers
        for line in set_reference_markers(project, args.session, near):
            print(line)
        return 0
    if args.still:
        return _still(args, project)
    if args.window:
        return _window(args, project)
    if not args.subject or not (args.task or args.standard):
        raise ArmcapError("give --subject S and --task T (or --standard) for the take")
    from app.workbench.capture_session import CaptureTake
    take = CaptureTake(project, args.subject, args.task or "standard", standard=args.standard,
                       session=args.session, trial=args.trial, codec=args.codec, seeds=args.seeds,
                       add_missing_subject=args.add_subject, add_missing_task=args.add_task)
    sources = open_sources(args)
    for c, s in enumerate(sources):
        print(f"camera {c + 1}: {s.info.describe()}", flush=True)
    return record(take, sources, args.seconds, process=not args.no_process, markers=args.markers,
                  threshold=args.threshold)


def record(take, sources, seconds, process=True, markers=7, threshold=None, open_file=open) -> int:
    """Record ``take`` from the open ``sources``, print a status line a second, finish into the study."""
    from app.core.capture.checks import disk_line
    from app.core.capture.recorder import free_bytes
    from app.workbench.capture_session import session_checkers
    checkers = session_checkers(take.project, take.session, len(sources), markers, threshold)
    for chk in checkers:
        if chk.reference_uv is not None:
            print(f"camera {chk.camera}: reference marker checked against ({chk.reference_uv[0]:.1f}, "
                  f"{chk.reference_uv[1]:.1f}) px, its place at calibration", flush=True)

    def tick(rec):
        parts = [f"{rec.elapsed_s:6.1f} s"]
        for cam, chk in zip(rec.cameras, checkers):
            line = ""
            if cam.source.latest is not None:
                res = chk.check(cam.source.latest.image)
                line = " " + res.count_line.split(": ", 1)[1]
                if not res.reference_ok:
                    line += " ⚠ " + res.reference_line.split(": ", 1)[1]
            parts.append(f"camera {cam.camera}: {cam.stats.frames} frames, {cam.stats.n_camera_dropped} dropped"
                         f"{'' if not cam.stats.armcap_dropped else f' (+{cam.stats.armcap_dropped} by armcap)'},{line}")
        parts.append(disk_line(free_bytes(rec.folder), rec.write_rate())[0])
        print(" | ".join(parts), flush=True)
    rec = take.start(sources, open_file=open_file)
    print(f"recording {take.trial_id} into {take.folder} ({take.codec}); Ctrl+C stops", flush=True)
    try:
        reason = take.wait(seconds, tick=tick)
    except KeyboardInterrupt:
        reason = "stopped by the operator (Ctrl+C)"
    finally:
        for s in sources:
            s.stop()
    result = take.finish(reason, process=process)
    for line in result.lines():
        print(line)
    if result.processed is not None:
        print(f"processed: {result.processed}")
    elif process and not result.error:
        from app.workbench.study_ops import trial_status
        lacks = [s for s in trial_status(take.project, result.entry)]
        if lacks:
            print(f"  to do: {'; '.join(lacks)}")
    if rec.error:
        print(f"armcap capture: error: {rec.error}", file=sys.stderr)
        return 2
    return 0


def _still(args, project) -> int:
    from app.core.errors import ArmcapError
    from app.workbench.capture_session import capture_stills
    if not args.session:
        raise ArmcapError("--still: give --session NAME (the calibration images belong to a session)")
    n = len(args.camera or args.simulate or [])
    for option, given in (("--guess", args.guess), ("--reference-marker", args.reference_marker)):
        if given and len(given) != n:
            raise ArmcapError(f"{option}: {len(given)} given for {n} cameras; give one per camera")
    sources = open_sources(args)
    try:
        for s in sources:
            s.start()
        notes: list[str] = []
        paths = capture_stills(project, args.session, sources, args.guess, args.points, notes=notes)
    finally:
        for s in sources:
            s.stop()
    project.save()
    for line in notes:
        print(line)
    for c, p in enumerate(paths):
        print(f"camera {c + 1}: calibration image {p}" + (" (calibrated)" if args.guess else ""))
    if args.reference_marker:
        from app.workbench.capture_session import set_reference_markers
        for line in set_reference_markers(project, args.session, parse_pixels(args.reference_marker), images=paths):
            print(line)
    return 0


def _window(args, project) -> int:
    """The window on the study with the Capture dock showing these cameras (``--screenshot``: a PNG)."""
    if args.screenshot and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    if args.simulate:
        from app.core.capture.simulated import SimulatedCamera
        sources = [SimulatedCamera(v, loop=True) for v in args.simulate]
        from app.workbench.capture_session import check_distinct
        check_distinct(list(args.simulate), [os.path.realpath(v) for v in args.simulate])
        for s in sources:
            s.open()
    else:
        sources = open_sources(args)
    from PySide6.QtWidgets import QApplication

    from app.widgets.capture import show_capture, wait_for_previews
    from app.widgets.main_window import MainWindow
    app = QApplication.instance() or QApplication(sys.argv[:1])
    win = MainWindow()
    win.resize(1600, 960)
    if args.screenshot:
        from app.cli.cmd_gui import no_modal_dialogs

        def to_stderr(title, message, details=""):
            line = "; ".join(x.strip() for x in str(message).splitlines() if x.strip())
            print(f"armcap capture: {title}: {line}", file=sys.stderr)
        win.report_error = to_stderr
        win.ask_save = lambda: "discard"
        win.relink_hook = lambda *_a: None      # no modal dialog: a missing video is printed as a problem
        win.offer_recovery = lambda *_a: None
        no_modal_dialogs(to_stderr)
    if not win.open_path(project.root):
        win.state.set_project(project)
    dock = show_capture(win, sources, args.subject, args.task, args.markers, session=args.session)
    if args.threshold:
        dock.panel.threshold.setValue(args.threshold)
    win.show()
    if args.screenshot:
        wait_for_previews(app, dock, 2.5)
        out = win.grab_png(args.screenshot)
        print(f"screenshot: {out}")
        dock.panel.close_sources()
        win.shutdown()
        return 0
    code = app.exec()
    dock.panel.close_sources()
    return int(code)
