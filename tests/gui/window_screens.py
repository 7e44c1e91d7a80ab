"""Screenshots of the window's pages and modes, to be looked at (a script, not a test).

    xvfb-run -s "-screen 0 1600x1000x24" .venv/bin/python tests/gui/window_screens.py OUTDIR [--study DIR]

Opens a copy of the study (default: the demo's first trial, made if needed) at
1600 × 960 and writes, each as the screen shows it (``screen_*.png``, the X
server's pixels) and as ``armcap gui --screenshot`` renders it (``grab_*.png``, :func:`app.widgets.view3d.grab_with_gl`):

* ``results``: the trial, then the Study results page once its tables are filled (its ``resultsReady``;
  a failure to read them, or none within a minute, ends the script with that line);
* ``large3d``: View ▸ Large 3-D view;
* ``labelling``: Edit ▸ Edit labels;
* ``cancel``: Process, Cancel after some samples, the view after it;
* ``new_trial``: the New trial dialog after ``cam1.mp4`` was given as camera 1's video.

With ``--sizes 1133x640,1280x720,…`` it writes, before those, at each size: the trial view
(``trial_WxH``), labelling (``labelling_WxH``) and the Study results page (``results_WxH``), named
by the size asked for (each line printed says the size it came out); with ``--sizes-only`` nothing else.
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--study", default=None)
    ap.add_argument("--trial", default="S01/drinking/1")
    ap.add_argument("--sizes", default="", help="window sizes WxH,WxH,… to shoot the trial view, labelling and "
                                                "the results at first")
    ap.add_argument("--sizes-only", action="store_true", help="only the shots at --sizes")
    args = ap.parse_args(argv)
    try:
        sizes = [tuple(int(v) for v in t.lower().split("x")) for t in args.sizes.split(",") if t.strip()]
    except ValueError:
        raise SystemExit(f"--sizes {args.sizes}: give window sizes as WxH,WxH (e.g. 1280x720,1366x768)") from None
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="window_screens_"))
    if args.study:
        src = Path(args.study)
    else:
        from app.core.pipeline.demo import ensure_first_trial
        src = ensure_first_trial()
    study = tmp / "study"
    shutil.copytree(src, study)

    from PySide6.QtCore import QSettings
    from PySide6.QtGui import QGuiApplication
    from PySide6.QtWidgets import QApplication
    app = QApplication.instance() or QApplication([])
    from app.widgets.main_window import MainWindow
    from app.widgets.view3d import grab_with_gl
    win = MainWindow(QSettings(str(tmp / "settings.ini"), QSettings.Format.IniFormat))
    win.ask_save = lambda: "discard"
    win.report_error = lambda *a: print("error:", *a[:2], file=sys.stderr)
    win.resize(1600, 960)
    win.move(0, 0)
    win.show()

    def settle(seconds=0.8, cond=None, timeout=60.0, what="the window"):
        t = time.perf_counter()
        while (cond is not None and not cond()) or time.perf_counter() - t < seconds:
            app.processEvents()
            time.sleep(0.01)
            if time.perf_counter() - t > timeout:
                raise SystemExit(f"timed out after {timeout:.0f} s waiting for {what}")

    def shoot(name, widget=None):
        widget = widget or win
        settle(0.6)
        grab_with_gl(widget).save(str(out / f"grab_{name}.png"))
        g = widget.frameGeometry()
        QGuiApplication.primaryScreen().grabWindow(0, g.x(), g.y(), g.width(), g.height()).save(
            str(out / f"screen_{name}.png"))
        print(f"{name}: {out / f'screen_{name}.png'} and grab_{name}.png ({widget.width()} x {widget.height()})")

    win.open_path(study, args.trial)
    settle(1.0, lambda: win.state.trial is not None and win.frames_ready())
    filled = {"v": None}
    win.results_tools.resultsReady.connect(lambda res: filled.__setitem__("v", res))
    win.pages.setCurrentIndex(1)
    status = win.results_tools.view.status
    settle(0.0, lambda: filled["v"] is not None or status.text().startswith("cannot"), timeout=60,
           what="the Study results tables")
    if filled["v"] is None:
        raise SystemExit(f"the Study results page says: {status.text()}")
    print(f"results: {status.text()}")
    for w, h in sizes:                                       # (a size under the window's least comes out larger)
        win.resize(w, h)
        tag = f"{w}x{h}"
        win.pages.setCurrentIndex(0)
        shoot(f"trial_{tag}")
        win.labelling.set_mode(True)
        shoot(f"labelling_{tag}")
        win.labelling.set_mode(False)
        win.pages.setCurrentIndex(1)
        shoot(f"results_{tag}")
    if args.sizes_only:
        win.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
        return 0
    win.resize(1600, 960)
    shoot("results")
    win.pages.setCurrentIndex(0)
    win.large_3d_action.setChecked(True)
    shoot("large3d")
    win.large_3d_action.setChecked(False)
    win.labelling.set_mode(True)
    shoot("labelling")
    win.labelling.set_mode(False)
    settle(0.5)
    done = {"v": None}
    win.processingFinished.connect(lambda c: done.__setitem__("v", c))
    win.process_current()
    settle(0.0, lambda: win.progress_samples >= 10, timeout=120)
    win.cancel_processing()
    settle(0.5, lambda: done["v"] is not None)
    shoot("cancel")
    from app.core.video.source import open_video
    from app.core.video.writer import write_video
    videos = tmp / "recordings"
    videos.mkdir()
    trial = win.state.trial
    for c in range(2):
        with open_video(trial.videos[c]) as v:
            write_video(videos / f"cam{c + 1}.mp4", (v.frame(i) for i in range(10)), 30.0, codec="h264")
    dlg = win.study_tools.ask_trial("S01", "fork")
    dlg.videos[0].setText(str(videos / "cam1.mp4"))
    dlg.propose_partners(0)
    dlg.move(200, 150)
    shoot("new_trial", dlg)
    dlg.reject()
    win.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
