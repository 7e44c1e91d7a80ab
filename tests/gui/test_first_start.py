"""The first start (issue 13 items 1-3, 11): what Qt lacks is said before it
starts (exit 2, the command that installs it), a bad PROJECT is exit 2 with
the reason and no PNG, Qt's window-manager noise stays off stderr, the
desktop entry validates, the icon and the task list ship, and the demo's
first trial is made on its own, quickly."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from app.cli.system_libs import check_xcb, install_hint, missing_libraries, wants_xcb
from app.core.errors import ArmcapError

ROOT = Path(__file__).resolve().parents[2]

#: ldd on a Debian machine lacking two xcb-util libraries (as seen in issue 13)
FAKE_LDD = """\
\tlinux-vdso.so.1 (0x00007ffd6a5f2000)
\tlibQt6XcbQpa.so.6 => /venv/PySide6/Qt/plugins/platforms/../../lib/libQt6XcbQpa.so.6 (0x00007f0c1c800000)
\tlibxcb-cursor.so.0 => /lib/x86_64-linux-gnu/libxcb-cursor.so.0 (0x00007f0c1c7f0000)
\tlibxcb-icccm.so.4 => not found
\tlibxcb-keysyms.so.1 => not found
\tlibxcb-icccm.so.4 => not found
\tlibxkbcommon-x11.so.0 => /lib/x86_64-linux-gnu/libxkbcommon-x11.so.0 (0x00007f0c1c7e0000)
\tlibc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x00007f0c1c400000)
"""


def test_missing_libraries_and_the_line_that_installs_them():
    missing = missing_libraries(FAKE_LDD)
    assert missing == ["libxcb-icccm.so.4", "libxcb-keysyms.so.1"]        # not libxcb-cursor0: it is there
    hint = install_hint(missing)
    assert hint.startswith("sudo apt-get install libxcb-icccm4 libxcb-keysyms1")
    assert "sudo dnf install xcb-util-wm xcb-util-keysyms" in hint
    assert install_hint(["libfoo-bar.so.3"]) == "sudo apt-get install libfoo-bar3"   # Debian's naming rule


def test_check_xcb_raises_one_line_with_the_hint(tmp_path):
    plugin = tmp_path / "PySide6/Qt/plugins/platforms/libqxcb.so"
    plugin.parent.mkdir(parents=True)
    plugin.write_bytes(b"")
    with pytest.raises(ArmcapError) as err:
        check_xcb(plugin, ldd=lambda p: FAKE_LDD)
    msg = str(err.value)
    assert "\n" not in msg and "libxcb-icccm.so.4, libxcb-keysyms.so.1" in msg and "apt-get install" in msg
    check_xcb(plugin, ldd=lambda p: FAKE_LDD.replace("=> not found", "=> /lib/x.so"))       # all there: fine


def test_wants_xcb_only_for_a_linux_display():
    if not sys.platform.startswith("linux"):
        pytest.skip("xcb is Linux's")
    assert wants_xcb({"DISPLAY": ":0"})
    assert not wants_xcb({"DISPLAY": ":0", "QT_QPA_PLATFORM": "offscreen"})
    assert wants_xcb({"QT_QPA_PLATFORM": "xcb"})
    assert not wants_xcb({})


def _armcap(*args, env=None, timeout=120):
    e = dict(os.environ if env is None else env)
    return subprocess.run([sys.executable, "-m", "app", *args], capture_output=True, text=True, timeout=timeout,
                          env=e, cwd=ROOT)


def test_gui_on_a_missing_folder_exits_2_with_the_reason_and_no_png(tmp_path):
    out = tmp_path / "x.png"
    r = _armcap("gui", str(tmp_path / "nonexistent"), "--screenshot", str(out))
    assert r.returncode == 2, r.stderr
    assert "no such folder" in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_gui_without_a_display_exits_2(tmp_path):
    if not sys.platform.startswith("linux"):
        pytest.skip("DISPLAY is X11's")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "QT_QPA_PLATFORM")}
    r = _armcap("gui", str(tmp_path), env=env)
    assert r.returncode == 2 and "no display" in r.stderr and "xvfb-run" in r.stderr


def test_qt_window_manager_noise_is_not_printed(capsys):
    from PySide6.QtCore import QtMsgType

    from app.cli.cmd_gui import qt_message
    qt_message(QtMsgType.QtWarningMsg, None, "This plugin does not support propagateSizeHints()")
    qt_message(QtMsgType.QtWarningMsg, None, "QXcbWindow: propagateSizeHints failed")
    assert capsys.readouterr().err == ""
    qt_message(QtMsgType.QtWarningMsg, None, "QPainter::begin: Paint device returned engine == 0")
    assert capsys.readouterr().err.strip() == "qt: QPainter::begin: Paint device returned engine == 0"


def test_resources_icon_desktop_entry_and_task_list():
    from PySide6.QtGui import QImage

    from app.cli.cmd_gui import icon_path
    from app.core.study.tasks import default_tasks, task_labels
    from app.workbench.project import DEFAULT_TASKS
    res = ROOT / "resources"
    assert (res / "armcap.svg").read_text().lstrip().startswith("<svg")
    img = QImage(str(res / "armcap.png"))
    assert (img.width(), img.height()) == (256, 256) and img.hasAlphaChannel()
    assert icon_path() == res / "armcap.png"
    entry = (res / "armcap.desktop").read_text()
    assert "Exec=armcap gui" in entry and "Icon=armcap" in entry
    if shutil.which("desktop-file-validate"):
        r = subprocess.run(["desktop-file-validate", str(res / "armcap.desktop")], capture_output=True, text=True)
        assert r.returncode == 0 and not r.stdout.strip(), r.stdout
    assert default_tasks() == tuple(DEFAULT_TASKS)         # the shipped list is the new project's
    assert task_labels()["drinking"] == "drinking from a cup"


@pytest.mark.slow
def test_the_first_demo_trial_is_made_on_its_own(tmp_path, monkeypatch):
    """Two takes generated and processed (not the whole demo): the trial the
    workbench opens first, with its offset found right."""
    monkeypatch.setenv("XDG_DATA_HOME", str(tmp_path))
    from app.cli.cmd_gui import DEFAULT_DEMO_TRIAL
    from app.core.pipeline.demo import ensure_first_trial
    from app.core.synthetic.demo_paths import FIRST_TAKES, first_trial_dir
    seen = []
    d = ensure_first_trial(phase=seen.append)
    assert d == first_trial_dir() and DEFAULT_DEMO_TRIAL in FIRST_TAKES
    study = json.loads((d / "study.json").read_text())
    assert [t["id"] for t in study["trials"]] == list(FIRST_TAKES)
    acc = json.loads((d / "accuracy.json").read_text())[DEFAULT_DEMO_TRIAL]
    assert acc["offset_found"] == acc["offset_true"] and acc["rms_3d_mm"] < 1.0
    assert seen == ["generating the first demo take", "processing the first demo take"]
    seen.clear()
    assert ensure_first_trial(phase=seen.append) == d and seen == []          # made once


def test_the_first_trial_child_relays_progress_then_returns_the_study(monkeypatch, tmp_path):
    """The child process's progress lines reach the window; its study is returned."""
    import app.core.pipeline.demo as DS
    from app.cli import demo_first
    monkeypatch.setattr(DS, "ensure_first_trial", lambda **kw: tmp_path)
    child = subprocess.Popen([sys.executable, "-c", "print('T generating the first demo take'); print('P 1 2');"
                              "print('noise'); print('P 2 2')"], stdout=subprocess.PIPE, text=True)
    phases, ticks = [], []
    got = demo_first.wait_child(child, lambda d, t: ticks.append((d, t)), lambda: False, phases.append)
    assert got == tmp_path and phases == ["generating the first demo take"] and ticks == [(1, 2), (2, 2)]
    assert child.returncode == 0
