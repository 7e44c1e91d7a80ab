"""Before Qt starts: does its platform plugin find the system libraries it
needs?  Qt's own answer is an abort (SIGABRT) with a hint that may name the
wrong library; here the plugin is checked with ``ldd`` first and the one
command that installs what is missing is printed instead (exit 2).

:func:`missing_libraries` reads ``ldd`` output ("libfoo.so.1 => not found");
:func:`install_hint` turns sonames into apt / dnf package names;
:func:`check_xcb` runs both on PySide6's ``libqxcb.so`` (and the Qt library
it loads, ``libQt6XcbQpa``) and raises :class:`ArmcapError` when a library is
missing.  No Qt import here.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

from app.core.errors import ArmcapError

#: soname -> (Debian/Ubuntu package, Fedora package)
PACKAGES = {
    "libxcb-cursor.so.0": ("libxcb-cursor0", "xcb-util-cursor"),
    "libxcb-icccm.so.4": ("libxcb-icccm4", "xcb-util-wm"),
    "libxcb-keysyms.so.1": ("libxcb-keysyms1", "xcb-util-keysyms"),
    "libxcb-image.so.0": ("libxcb-image0", "xcb-util-image"),
    "libxcb-render-util.so.0": ("libxcb-render-util0", "xcb-util-renderutil"),
    "libxcb-util.so.1": ("libxcb-util1", "xcb-util"),
    "libxcb-xkb.so.1": ("libxcb-xkb1", "libxcb"),
    "libxcb-randr.so.0": ("libxcb-randr0", "libxcb"),
    "libxcb-shape.so.0": ("libxcb-shape0", "libxcb"),
    "libxcb-shm.so.0": ("libxcb-shm0", "libxcb"),
    "libxcb-sync.so.1": ("libxcb-sync1", "libxcb"),
    "libxcb-xfixes.so.0": ("libxcb-xfixes0", "libxcb"),
    "libxcb-render.so.0": ("libxcb-render0", "libxcb"),
    "libxcb-xinput.so.0": ("libxcb-xinput0", "libxcb"),
    "libxcb-glx.so.0": ("libxcb-glx0", "libxcb"),
    "libxcb.so.1": ("libxcb1", "libxcb"),
    "libxkbcommon-x11.so.0": ("libxkbcommon-x11-0", "libxkbcommon-x11"),
    "libxkbcommon.so.0": ("libxkbcommon0", "libxkbcommon"),
    "libX11-xcb.so.1": ("libx11-xcb1", "libX11-xcb"),
    "libX11.so.6": ("libx11-6", "libX11"),
    "libSM.so.6": ("libsm6", "libSM"),
    "libICE.so.6": ("libice6", "libICE"),
    "libEGL.so.1": ("libegl1", "libglvnd-egl"),
    "libGL.so.1": ("libgl1", "libglvnd-glx"),
    "libOpenGL.so.0": ("libopengl0", "libglvnd-opengl"),
    "libfontconfig.so.1": ("libfontconfig1", "fontconfig"),
    "libfreetype.so.6": ("libfreetype6", "freetype"),
    "libdbus-1.so.3": ("libdbus-1-3", "dbus-libs"),
    "libglib-2.0.so.0": ("libglib2.0-0", "glib2"),
}

_NOT_FOUND = re.compile(r"^\s*(\S+)\s*=>\s*not found", re.M)


def missing_libraries(ldd_output: str) -> list[str]:
    """Sonames ``ldd`` could not resolve, in order, without repeats."""
    return list(dict.fromkeys(_NOT_FOUND.findall(ldd_output)))


def _guess_apt(soname: str) -> str:
    """Debian's naming rule: libfoo-bar.so.N -> libfoo-barN (libfoo-bar-N after a digit)."""
    m = re.match(r"^(lib[\w+.-]*?)\.so\.(\d+)", soname)
    if not m:
        return soname
    base, n = m.groups()
    return f"{base.lower()}{'-' if base[-1].isdigit() else ''}{n}"


def install_hint(missing: list[str]) -> str:
    """The one line that installs the missing sonames: the apt command, and
    the dnf one in brackets (Fedora's names)."""
    apt = list(dict.fromkeys(PACKAGES.get(s, (_guess_apt(s), None))[0] for s in missing))
    dnf = list(dict.fromkeys(PACKAGES[s][1] for s in missing if s in PACKAGES))
    line = f"sudo apt-get install {' '.join(apt)}"
    if dnf:
        line += f"  (Fedora: sudo dnf install {' '.join(dnf)})"
    return line


def xcb_plugin() -> Path | None:
    """PySide6's xcb platform plugin, found without importing Qt."""
    import importlib.util
    spec = importlib.util.find_spec("PySide6")
    if spec is None or not spec.submodule_search_locations:
        return None
    for base in spec.submodule_search_locations:
        p = Path(base) / "Qt" / "plugins" / "platforms" / "libqxcb.so"
        if p.is_file():
            return p
    return None


def _ldd(path: Path) -> str:
    try:
        return subprocess.run(["ldd", str(path)], capture_output=True, text=True, timeout=20).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def wants_xcb(env=None) -> bool:
    """Qt will use its xcb plugin: Linux, a display, and no other platform asked for."""
    env = os.environ if env is None else env
    plat = env.get("QT_QPA_PLATFORM", "").split(":")[0].strip().lower()
    if not sys.platform.startswith("linux") or plat not in ("", "xcb"):
        return False
    return plat == "xcb" or (bool(env.get("DISPLAY")) and not env.get("WAYLAND_DISPLAY"))


def check_xcb(plugin: Path | None = None, ldd=_ldd) -> None:
    """Raise :class:`ArmcapError` naming the missing libraries and the install
    command when the xcb plugin (or the Qt library it loads) cannot be loaded."""
    plugin = plugin or xcb_plugin()
    if plugin is None or shutil.which("ldd") is None and ldd is _ldd:
        return
    out = ldd(plugin)
    qpa = plugin.parents[2] / "lib" / "libQt6XcbQpa.so.6"
    if qpa.is_file():
        out += "\n" + ldd(qpa)
    missing = missing_libraries(out)
    missing = [m for m in missing if not m.startswith("libQt6")]    # Qt's own: found through the plugin's rpath
    if missing:
        raise ArmcapError(f"Qt's xcb platform plugin ({plugin.name}) cannot load: missing "
                          f"{', '.join(missing)}; install them with: {install_hint(missing)}")
