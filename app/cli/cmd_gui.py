"""armcap gui — the workbench window.

``armcap gui [PROJECT] [--demo] [--trial ID] [--frame N] [--labels] [--screenshot OUT.png]``

PROJECT is a project folder (armcap_project.json), a study folder
(study.json) or a processed trial folder.  ``--demo`` opens the bundled demo
study (generated and processed once, in the user data folder).  With
``--screenshot`` the window opens, shows that trial and frame, renders
itself to the PNG and exits; it works without a display (Qt's offscreen
platform is used when there is none).  ``--labels`` starts in the labelling mode
(Edit ▸ Edit labels).
"""
from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

log = logging.getLogger("app.gui")

#: The trial the demo study opens on (its first task take; prepared first on a fresh install).
DEFAULT_DEMO_TRIAL = "S01/drinking/1"


def register(sub) -> None:
    p = sub.add_parser("gui", help="open the workbench window (default: the demo study)",
                       description="Open the workbench: study browser, both videos on one timeline with "
                       "overlays, stick diagrams and angle-time graphs, processing on a worker thread.")
    p.add_argument("project", nargs="?", metavar="PROJECT", help="project, study or processed-trial folder")
    p.add_argument("--demo", action="store_true", help="open the demo study (made on first use)")
    p.add_argument("--trial", metavar="ID",
                   help="trial to show, e.g. S01/occlusion/1 (default: the first task take, not a standard-"
                        f"position take; in the demo study {DEFAULT_DEMO_TRIAL})")
    p.add_argument("--frame", type=int, metavar="N", help="common frame (camera 1's numbering) to show")
    p.add_argument("--labels", action="store_true", help="start in the labelling mode (Edit > Edit labels)")
    p.add_argument("--screenshot", metavar="OUT.png", help="render the window to OUT.png and exit")
    p.add_argument("--timeout", type=float, default=600.0,
                   help="--screenshot: seconds to wait for the trial to be shown (default 600)")
    p.add_argument("--size", default="1600x960", help="window size WxH (default 1600x960)")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.errors import ArmcapError

    if args.screenshot and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    if not args.project and not args.demo:
        args.demo = True
    from PySide6.QtCore import QEventLoop, QTimer
    from PySide6.QtWidgets import QApplication

    from app.workbench.logs import setup_logging
    log_file = setup_logging()
    from app.workbench.logs import enable_crash_log
    enable_crash_log()                          # native crashes: every thread's stack in crash.log
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("armcap")
    app.setOrganizationName("armcap")
    from app.widgets.qt_main_window import MainWindow
    from app.workbench.workers import FunctionWorker

    win = MainWindow()
    try:
        w, h = (int(x) for x in str(args.size).lower().split("x"))
        win.resize(w, h)
    except ValueError:
        raise ArmcapError(f"--size '{args.size}' is not WxH") from None
    failures: list[str] = []
    if args.screenshot:
        def to_stderr(title, message, details=""):
            failures.append(f"{title}: {message}")
            print(f"armcap gui: {title}: {message}", file=sys.stderr)
        win.report_error = to_stderr
        win.ask_save = lambda: "discard"
        win.relink_hook = lambda *_a: None      # no modal dialog: a missing video is printed as a problem
        win.offer_recovery = lambda *_a: None   # nor the recovery offer
    else:
        _install_excepthook(win)
    win.show()
    log.info("workbench started; log file %s", log_file)

    def open_it(path):
        if args.labels:
            win.trialOpened.connect(lambda _tid: win.labelling.set_mode(True))
        win.open_path(path, args.trial, args.frame)

    job = None
    if args.demo and not args.project:
        from app.core.demo_study import ensure_processed_demo
        win.statusBar().showMessage("preparing the demo study (first use: generating and processing)…")
        win.progress.show()
        job = FunctionWorker(lambda progress, should_stop: ensure_processed_demo(progress=progress,
                                                                                 should_stop=should_stop),
                             "demo study", win)
        job.progress.connect(lambda d, t: (win.progress.setMaximum(max(t, 1)), win.progress.setValue(d)))
        job.result.connect(lambda p: (win.progress.hide(), open_it(p)))
        job.failed.connect(lambda msg, tb: (win.progress.hide(), win.show_error("Demo study", msg, tb)))
        job.start()
    else:
        path = Path(args.project)
        QTimer.singleShot(0, lambda: open_it(path))

    if not args.screenshot:
        code = app.exec()
        if job is not None:
            job.cancel()
            job.wait(5000)
        return int(code)

    # --screenshot: wait for the trial's frame on both views (or a failure), then grab
    loop = QEventLoop()
    done = {"ok": False}

    def check():
        if win.frames_ready() and win._trial_loader is None:
            done["ok"] = True
            loop.quit()
        elif failures and win.state.trial is None and (job is None or job.isFinished()) \
                and win._trial_loader is None:
            loop.quit()
    poll = QTimer()
    poll.setInterval(50)
    poll.timeout.connect(check)
    poll.start()
    QTimer.singleShot(int(args.timeout * 1000), loop.quit)
    loop.exec()
    poll.stop()
    settle = QEventLoop()                      # let plots and overlays paint once more
    QTimer.singleShot(300, settle.quit)
    settle.exec()
    out = win.grab_png(args.screenshot)
    shown = win.state.trial.id if win.state.trial is not None else "no trial"
    print(f"{out}: {win.width()}x{win.height()} window, {shown}, frame {win.state.frame}")
    win.shutdown()
    if job is not None:
        job.cancel()
        job.wait(5000)
    win.close()
    if not done["ok"]:
        raise ArmcapError("the trial was not shown in time" + (f" ({failures[0]})" if failures else ""))
    return 0


def _install_excepthook(win) -> None:
    """An exception escaping a slot is logged and shown, never lost."""
    import traceback
    previous = sys.excepthook

    def hook(etype, value, tb):
        text = "".join(traceback.format_exception(etype, value, tb))
        log.error("unhandled exception:\n%s", text)
        try:
            win.show_error("Unexpected error", f"{etype.__name__}: {value}", text)
        except Exception:  # noqa: BLE001
            previous(etype, value, tb)
    sys.excepthook = hook
