"""armcap gui — the workbench window.

``armcap gui [STUDY] [--demo] [--trial ID] [--frame N] [--labels] [--screenshot OUT.png]``

STUDY is a study folder (its one record, study.json, which ``armcap study``, ``report``,
``export`` and the demo read and write too; an older folder's ``armcap_project.json`` is migrated
on open, the old file kept) or a processed trial's folder.  ``--demo`` opens the bundled demo
study (generated and processed once, in the user data folder).  With
``--screenshot`` the window opens, shows that trial and frame, renders
itself to the PNG and exits; it works without a display (Qt's offscreen
platform is used when there is none).  ``--labels`` starts in the labelling mode
(Edit ▸ Edit labels).

Before Qt starts (:func:`check_before_qt`): a STUDY that does not exist, a
``--screenshot`` place that cannot be written, no display, or system libraries Qt's xcb plugin lacks (:mod:`app.cli.system_libs`)
are one line and exit 2.  On the demo's first use, its first trial is made in
a child process while Qt loads (:mod:`app.cli.demo_first`) and shown; the
whole demo follows in the background and then replaces it at the same trial
and frame.  ``--screenshot`` writes no PNG when no trial was shown (exit 2,
with the reason).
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
    p.add_argument("project", nargs="?", metavar="STUDY", help="study folder (study.json) or processed trial folder")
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


#: Qt warnings that say nothing to the operator (kept out of stderr; still in the log at debug level):
#: window-manager features a platform lacks ("This plugin does not support propagateSizeHints()").
QT_NOISE = ("propagateSizeHints", "This plugin does not support")


def check_before_qt(args) -> None:
    """What would make Qt abort, said as one line (ArmcapError, exit 2) before it starts:
    a STUDY that does not exist, no display to open a window on, or system
    libraries the xcb platform plugin lacks (with the command that installs them)."""
    from app.cli.system_libs import check_xcb, wants_xcb
    from app.core.errors import ArmcapError
    from app.core.files.place import check_output_place
    if args.project and not Path(args.project).exists():
        raise ArmcapError(f"{args.project}: no such folder or file; give a study folder (study.json), a processed "
                          "trial's folder, or --demo")
    if args.screenshot:
        if Path(args.screenshot).suffix.lower() != ".png":
            raise ArmcapError(f"--screenshot {args.screenshot}: the window is written as a PNG; give a name "
                              "ending in .png")
        check_output_place(args.screenshot, kind="file", option="--screenshot")
    if not args.timeout > 0:
        raise ArmcapError(f"--timeout {args.timeout:g}: give a positive number of seconds")
    plat = os.environ.get("QT_QPA_PLATFORM", "")
    if (sys.platform.startswith("linux") and not plat and not os.environ.get("DISPLAY")
            and not os.environ.get("WAYLAND_DISPLAY")):
        raise ArmcapError("no display to open the window on (DISPLAY is not set): run it in a desktop session, "
                          "under xvfb-run, or with --screenshot OUT.png")
    if wants_xcb():
        check_xcb()


def qt_message(kind, context, message: str) -> None:
    """Qt's message handler: :data:`QT_NOISE` and debug messages are dropped
    (logged at debug level), the rest goes to stderr as one line."""
    from PySide6.QtCore import QtMsgType
    if any(n in message for n in QT_NOISE) or kind == QtMsgType.QtDebugMsg:
        log.debug("qt: %s", message)
        return
    print(f"qt: {message}", file=sys.stderr)


def install_message_filter() -> None:
    from PySide6.QtCore import qInstallMessageHandler
    qInstallMessageHandler(qt_message)


def icon_path() -> Path | None:
    """The application icon: resources/armcap.png of a source checkout, else
    the one installed under <prefix>/share/icons."""
    here = Path(__file__).resolve().parents[2] / "resources" / "armcap.png"
    installed = Path(sys.prefix) / "share" / "icons" / "hicolor" / "256x256" / "apps" / "armcap.png"
    return next((p for p in (here, installed) if p.is_file()), None)


def run(args) -> int:
    from app.core.errors import ArmcapError

    if args.screenshot and not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
    if not args.project and not args.demo:
        args.demo = True
    check_before_qt(args)
    child = None
    if args.demo and not args.project and args.trial in (None, DEFAULT_DEMO_TRIAL):
        from app.cli import demo_first
        child = demo_first.take_early()        # started before the command line was parsed
        if child is None and demo_first.needed():
            child = demo_first.start_child()   # the first trial is made while Qt loads
    args._first_child = child
    from PySide6.QtCore import QEventLoop, QTimer
    from PySide6.QtGui import QIcon
    from PySide6.QtWidgets import QApplication

    install_message_filter()

    from app.workbench.logs import setup_logging
    log_file = setup_logging()
    from app.workbench.logs import enable_crash_log
    enable_crash_log()                          # native crashes: every thread's stack in crash.log
    app = QApplication.instance() or QApplication(sys.argv[:1])
    app.setApplicationName("armcap")
    app.setOrganizationName("armcap")
    icon = icon_path()
    if icon is not None:
        app.setWindowIcon(QIcon(str(icon)))
    from app.widgets.main_window import MainWindow
    from app.workbench.workers import FunctionWorker

    win = MainWindow()
    try:
        w, h = (int(x) for x in str(args.size).lower().split("x"))
        win.resize(w, h)
    except ValueError:
        raise ArmcapError(f"--size '{args.size}' is not WxH") from None
    failures: list[str] = []
    restore_dialogs = None
    if args.screenshot:
        def to_stderr(title, message, details=""):
            line = "; ".join(x.strip().rstrip(":") for x in str(message).splitlines() if x.strip())
            failures.append(f"{title}: {line}")
            print(f"armcap gui: {title}: {line}", file=sys.stderr)
        win.report_error = to_stderr
        win.ask_save = lambda: "discard"
        win.relink_hook = lambda *_a: None      # no modal dialog: a missing video is printed as a problem
        win.offer_recovery = lambda *_a: None   # nor the recovery offer
        restore_dialogs = no_modal_dialogs(to_stderr)   # nor any other: a headless run never waits on one
    else:
        _install_excepthook(win)
    win.show()
    log.info("workbench started; log file %s", log_file)

    def open_it(path):
        if args.labels:
            win.trialOpened.connect(lambda _tid: win.labelling.set_mode(True))
        win.open_path(path, args.trial, args.frame)

    jobs: list = []
    if args.demo and not args.project:
        jobs = _start_demo(win, args, open_it, FunctionWorker)
    else:
        path = Path(args.project)
        QTimer.singleShot(0, lambda: open_it(path))

    if not args.screenshot:
        code = app.exec()
        _stop_jobs(jobs, child)
        return int(code)

    # --screenshot: wait for the trial's frame on every view (or a failure), then grab
    import time
    loop = QEventLoop()
    done = {"ok": False, "failed_at": None}

    def check():
        if win._trial_loader is not None:      # a trial is still being opened
            return
        if win.frames_ready():
            done["ok"] = True
            loop.quit()
        elif failures:
            # a problem was reported (a video not found, a trial that would not open): what can be shown is
            # shown at once or not at all - the run never waits out --timeout behind it
            done["failed_at"] = done["failed_at"] or time.monotonic()
            if win.state.trial is None and all(j.isFinished() for j in jobs):
                loop.quit()
            elif win.state.trial is not None and time.monotonic() - done["failed_at"] > FAILURE_SETTLE_S:
                done["ok"] = True               # the trial is shown with its problems (e.g. "no video")
                loop.quit()
    poll = QTimer()
    poll.setInterval(50)
    poll.timeout.connect(check)
    poll.start()
    QTimer.singleShot(int(args.timeout * 1000), loop.quit)
    loop.exec()
    poll.stop()
    try:
        if done["ok"]:                         # only a shown trial is worth a picture (an empty window is not)
            settle = QEventLoop()              # let plots and overlays paint once more
            QTimer.singleShot(300, settle.quit)
            settle.exec()
            out = win.grab_png(args.screenshot)
            with_problems = f" ({len(failures)} problem(s) printed above)" if failures else ""
            print(f"{out}: {win.width()}x{win.height()} window, {win.state.trial.id}, frame {win.state.frame}"
                  f"{with_problems}")
    finally:
        win.shutdown()                         # the workers end before Qt does, whatever happened
        _stop_jobs(jobs, child)
        win.close()
        if restore_dialogs is not None:
            restore_dialogs()
    if not done["ok"]:
        if failures and win.state.trial is None:
            raise ArmcapError(f"no screenshot: {failures[0]}")
        what = "the trial was not shown" if win.state.trial is None else "the frames were not shown"
        raise ArmcapError(f"no screenshot: {what} within --timeout {args.timeout:g} s (nothing written)")
    return 0


#: Seconds the window may still paint after a reported problem before the screenshot is taken.
FAILURE_SETTLE_S = 1.5


def no_modal_dialogs(report):
    """For a headless run (``--screenshot``): every modal dialog Qt would show is answered at once
    instead - a message box is printed through ``report(title, text)`` and answered with its default
    "no" (Cancel, No, Close); a dialog's ``exec`` is rejected; a file or input dialog returns nothing.
    Nothing ever waits for an operator who is not there.  Returns the function that puts Qt's own
    dialogs back."""
    from PySide6.QtWidgets import QDialog, QFileDialog, QInputDialog, QMessageBox

    saved = [(cls, name, cls.__dict__[name]) for cls, names in (
        (QMessageBox, ("question", "warning", "critical", "information", "exec")), (QDialog, ("exec",)),
        (QFileDialog, ("getOpenFileName", "getSaveFileName", "getOpenFileNames", "getExistingDirectory")),
        (QInputDialog, ("getText", "getItem", "getInt", "getDouble"))) for name in names if name in cls.__dict__]

    def box(kind):
        def answer(parent, title, text, *a, **kw):
            report(title, text)
            return QMessageBox.StandardButton.No if kind == "question" else QMessageBox.StandardButton.Close
        return staticmethod(answer)
    for kind in ("question", "warning", "critical", "information"):
        setattr(QMessageBox, kind, box(kind))
    QMessageBox.exec = lambda self: (report(self.windowTitle() or "Message", self.text()),
                                     int(QMessageBox.StandardButton.Cancel.value))[1]
    QDialog.exec = lambda self: (report(self.windowTitle() or "Dialog", "not shown (no one to answer it)"),
                                 int(QDialog.DialogCode.Rejected.value))[1]
    for name in ("getOpenFileName", "getSaveFileName"):
        setattr(QFileDialog, name, staticmethod(lambda *a, **kw: ("", "")))
    QFileDialog.getOpenFileNames = staticmethod(lambda *a, **kw: ([], ""))
    QFileDialog.getExistingDirectory = staticmethod(lambda *a, **kw: "")
    for name in ("getText", "getItem", "getInt", "getDouble"):
        setattr(QInputDialog, name, staticmethod(lambda *a, **kw: (None, False)))

    def restore():
        for cls, name, value in saved:
            setattr(cls, name, value)
        for cls, name in ((QMessageBox, "exec"), (QMessageBox, "question"), (QMessageBox, "warning"),
                          (QMessageBox, "critical"), (QMessageBox, "information"), (QDialog, "exec"),
                          (QFileDialog, "getOpenFileName"), (QFileDialog, "getSaveFileName"),
                          (QFileDialog, "getOpenFileNames"), (QFileDialog, "getExistingDirectory"),
                          (QInputDialog, "getText"), (QInputDialog, "getItem"), (QInputDialog, "getInt"),
                          (QInputDialog, "getDouble")):
            if not any(c is cls and n == name for c, n, _ in saved) and name in cls.__dict__:
                delattr(cls, name)              # was inherited: the patch goes, the inherited one shows
    return restore


def _stop_jobs(jobs, child) -> None:
    """Stop the demo workers (and the first-trial child process they may be reading)."""
    for j in jobs:
        j.cancel()
    if child is not None and child.poll() is None:
        child.terminate()                      # its worker is blocked reading the child's output
    for j in jobs:
        j.wait(5000)


def _start_demo(win, args, open_it, FunctionWorker) -> list:
    """Open the demo study.  Processed already: open it.  Else first a study of
    just the first trial (seconds), shown as soon as it is ready, while the
    whole demo is made in the background and then opened in its place at the
    same trial and frame.  The progress bar names what it counts."""
    from app.core.pipeline.demo import ensure_first_trial, ensure_processed_demo
    from app.core.synthetic.demo_paths import FIRST_TAKES, first_trial_dir, processed_demo
    phase = {"text": "preparing the demo"}

    def set_phase(text):
        phase["text"] = text

    def show_progress(d, t):
        win.progress.show()
        win.progress.setFormat(f"{phase['text']}: %v / %m")
        win.progress.setMaximum(max(t, 1))
        win.progress.setValue(d)
        win.statusBar().showMessage(f"{phase['text']} ({d} of {t} steps done)…")

    def failed(msg, tb):
        win.progress.hide()
        win.show_error("Demo study", msg, tb)

    ready = processed_demo()
    full = FunctionWorker(lambda progress, should_stop: ensure_processed_demo(
        progress=progress, should_stop=should_stop, phase=set_phase), "demo study", win)
    full.progress.connect(show_progress)
    full.failed.connect(failed)
    first_needed = ready is None and (args.trial is None or args.trial in FIRST_TAKES)
    if ready is not None:
        win.statusBar().showMessage("opening the demo study…")
        QTimer_single(0, lambda: open_it(ready))
        return []
    if not first_needed:
        win.progress.show()
        full.result.connect(lambda p: (win.progress.hide(), open_it(p)))
        full.start()
        return [full]
    from app.cli.demo_first import wait_child
    child = getattr(args, "_first_child", None)
    first = FunctionWorker(lambda progress, should_stop: wait_child(child, progress, should_stop, set_phase)
                           if child is not None else ensure_first_trial(progress=progress, should_stop=should_stop,
                                                                        phase=set_phase), "first demo trial", win)
    first.progress.connect(show_progress)
    first.failed.connect(failed)

    def first_ready(path):
        win.progress.hide()
        if args.trial is None:
            args.trial = DEFAULT_DEMO_TRIAL if DEFAULT_DEMO_TRIAL in FIRST_TAKES else FIRST_TAKES[-1]
        log.info("first demo trial ready in %s; the rest of the demo follows in the background", path)
        open_it(path)
        if not args.screenshot:
            full.start()                       # the rest of the demo, in the background

    def full_ready(path):
        win.progress.hide()
        cur = win.state.trial
        if cur is None or Path(cur.project.root).resolve() != first_trial_dir().resolve():
            win.statusBar().showMessage("demo study ready", 5000)   # the operator opened something else
            return
        tid, frame = cur.id, win.state.frame
        log.info("demo study ready in %s: reopened at %s, frame %s", path, tid, frame)
        win.statusBar().showMessage("demo study ready: every take", 5000)
        win.open_path(path, tid, frame)
    first.result.connect(first_ready)
    full.result.connect(full_ready)
    win.progress.show()
    first.start()
    return [first, full]


def QTimer_single(ms, fn):
    from PySide6.QtCore import QTimer
    QTimer.singleShot(ms, fn)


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
