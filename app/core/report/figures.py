"""Report figures (matplotlib Figure + Agg canvas; no pyplot state, no Qt,
the process-wide backend left alone).

* :func:`stick_figure` — the arm 3 → 4 → wrist point M → 7 drawn frame over
  frame in the XY (top), XZ (front) and YZ (side) planes (mm, equal aspect)
  and in each camera's image plane (pixels, v down) from the 2-D tracks;
  every frame thin (light → dark grey with time), the first bold blue, the
  last bold red.
* :func:`angle_figure` — angle–time graphs per joint (shoulder 3 curves,
  elbow 2 with forearm rotation drawn as ψ − 90°, wrist 3), time in s,
  every curve named with its clinical meaning; a gap is a gap (NaN breaks
  the line, unprocessed stretches too) and gap-filled samples are marked ×.
* :func:`range_figure` — the study's mean ranges per task beside the normal
  range of motion.

:func:`save_figure` writes PNG / SVG / PDF atomically with editable text
(``svg.fonttype = 'none'``, ``pdf.fonttype = 42``).
"""
from __future__ import annotations

import io
import textwrap
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure

from app.core.files.atomic import atomic_target
from app.core.kinematics.angles import CLINICAL
from app.core.kinematics.markers import wrist_point

#: No text below 8 pt: the figures are A4 wide, shown at that width in the HTML column (~1170 px).
RC = {"svg.fonttype": "none", "pdf.fonttype": 42, "ps.fonttype": 42, "font.size": 8.0,
      "axes.titlesize": 9.0, "axes.labelsize": 8.0, "legend.fontsize": 8.0, "xtick.labelsize": 8.0,
      "ytick.labelsize": 8.0}
MIN_PT = 8.0
PNG_DPI = 300.0          # PNG files and embedded PNGs
A4_LANDSCAPE = (11.69, 8.27)
A4_PORTRAIT = (8.27, 11.69)
SYMBOL = {"phi": "φ", "theta": "θ", "psi": "ψ"}
FILLED_MARKER = "x"
CMAP = "Greys"
PLANES = (("XY (top)", 0, 1), ("XZ (front)", 0, 2), ("YZ (side)", 1, 2))


def new_figure(size=A4_LANDSCAPE, dpi: float = 100.0) -> Figure:
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _with_rc(fn):
    def wrap(*a, **kw):
        with matplotlib.rc_context(RC):
            return fn(*a, **kw)
    wrap.__name__, wrap.__doc__ = fn.__name__, fn.__doc__
    return wrap


# --------------------------------------------------------------------------
# stick diagrams
# --------------------------------------------------------------------------
def stick_points(P: np.ndarray, m_ratio: float) -> np.ndarray:
    """(F, 7, D) markers -> (F, 4, D) chain 3, 4, M, 7 (D = 3 or 2)."""
    P = np.asarray(P, float)
    M = wrist_point(P, m_ratio) if P.shape[-1] == 3 else (1 - m_ratio) * P[:, 4] + m_ratio * P[:, 5]
    return np.stack([P[:, 2], P[:, 3], M, P[:, 6]], axis=1)


def _draw_sticks(ax, S: np.ndarray, a: int, b: int, cmap) -> int:
    """Draw chains S (F, 4, D) projected on coordinates a, b; returns frames drawn."""
    F = S.shape[0]
    segs, cols = [], []
    t = np.linspace(0.3, 0.9, max(F, 2))
    for i in range(F):
        for k in range(3):
            p, q = S[i, k, [a, b]], S[i, k + 1, [a, b]]
            if np.all(np.isfinite(p)) and np.all(np.isfinite(q)):
                segs.append([p, q])
                cols.append(cmap(t[i]))
    if segs:
        ax.add_collection(LineCollection(segs, colors=cols, linewidths=0.5, alpha=0.8))
    ok = [i for i in range(F) if np.isfinite(S[i][:, [a, b]]).all()]
    if ok:
        for i, style, lab in ((ok[0], dict(color="#1f4e9c"), "start"), (ok[-1], dict(color="#c0392b"), "end")):
            ax.plot(S[i, :, a], S[i, :, b], "-o", lw=2.2, ms=3.5, label=f"{lab} (sample {i})", **style)
        for k, lab in enumerate(("3", "4", "M", "7")):
            ax.annotate(lab, (S[ok[0], k, a], S[ok[0], k, b]), textcoords="offset points", xytext=(3, 3),
                        fontsize=MIN_PT, color="#1f4e9c")
    allp = S[:, :, [a, b]].reshape(-1, 2)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    if len(allp):
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        half = 0.53 * max(float((hi - lo).max()), 1.0)      # equal spans: a square, equal-aspect box
        c = 0.5 * (lo + hi)
        ax.set_xlim(c[0] - half, c[0] + half)
        ax.set_ylim(c[1] - half, c[1] + half)
    ax.set_aspect("equal", adjustable="box")
    return len(ok)


@_with_rc
def stick_figure(trial, step: int = 1, images: bool = True, size=A4_LANDSCAPE, dpi: float = 100.0) -> Figure:
    """Stick diagrams of a :class:`~app.core.formats.trial_folder.TrialData`."""
    cmap = matplotlib.colormaps[CMAP]
    P = trial.points[::step]
    S = stick_points(P, trial.m_ratio)
    have_img = images and bool(trial.tracks)
    fig = new_figure(size, dpi)
    rows = 2 if have_img else 1
    axes = fig.subplots(rows, 3, squeeze=False)
    fig.suptitle(f"Stick diagrams — {trial.id}: arm 3 → 4 → M → 7, every "
                 f"{'' if step == 1 else f'{step}th '}processed frame "
                 f"({trial.fps / trial.every * (1 / step):.3g} samples/s), light → dark grey = time", fontsize=10)
    u = trial.units
    for j, (name, a, b) in enumerate(PLANES):
        ax = axes[0, j]
        n = _draw_sticks(ax, S, a, b, cmap)
        ax.set_title(f"{name} plane, {n} frames")
        ax.set_xlabel(f"{'XYZ'[a]} ({u})")
        ax.set_ylabel(f"{'XYZ'[b]} ({u})")
        ax.grid(True, lw=0.3, alpha=0.5)
        if j == 0:
            handles, labels = ax.get_legend_handles_labels()
    if have_img:
        offs = trial.offsets
        sizes = trial.image_sizes
        for j in range(3):
            ax = axes[1, j]
            if j >= len(trial.tracks):
                ax.axis("off")
                continue
            t = trial.tracks[j]
            off = offs[t.camera - 1] if t.camera - 1 < len(offs) else 0
            uv = t.at_camera1_frames(trial.frames, off)[::step]
            S2 = stick_points(uv, trial.m_ratio)
            n = _draw_sticks(ax, S2, 0, 1, cmap)
            ax.set_title(f"camera {t.camera} image plane, {n} frames")
            ax.set_xlabel("u (px, column →)")
            ax.set_ylabel("v (px, row ↓)")
            ax.invert_yaxis()
            ax.grid(True, lw=0.3, alpha=0.5)
            sz = sizes[t.camera - 1] if t.camera - 1 < len(sizes) else None
            if sz:
                ax.set_title(f"camera {t.camera} image plane ({sz[0]}×{sz[1]}), {n} frames")
        if len(trial.tracks) < 3:
            note = ("Image planes: the 2-D tracks at the same camera-1 frames (camera k's frame = camera-1 "
                    f"frame + offset k); offsets {', '.join(str(o) for o in offs)}; M from markers 5, 6 with "
                    f"r = {trial.m_ratio:.3f}")
            # wrapped to the width of the empty panel (about 44 characters of 8 pt), never past the page edge
            axes[1, 2].text(0.0, 0.9, "\n".join(textwrap.wrap(note, 44)), transform=axes[1, 2].transAxes,
                            va="top", fontsize=MIN_PT)
    # fixed margins: tight_layout would draw the whole figure once more
    if have_img and len(trial.tracks) < 3:
        axes[1, 2].legend(handles, labels, loc="lower left")
        fig.subplots_adjust(left=0.07, right=0.98, bottom=0.07, top=0.91, wspace=0.28, hspace=0.3)
    else:
        fig.legend(handles, labels, loc="lower center", ncol=2)
        fig.subplots_adjust(left=0.07, right=0.98, bottom=0.16, top=0.88, wspace=0.28)
    return fig


# --------------------------------------------------------------------------
# angle-time graphs
# --------------------------------------------------------------------------
def curve_label(col: str) -> str:
    """'φ flexion (+) / extension (−)'; elbow ψ as forearm rotation ψ − 90°."""
    parts = col.split("_", 1)
    rest = parts[1] if len(parts) > 1 else col
    pos, neg, off = CLINICAL.get(col, ("+", "−", 0.0))
    if rest in SYMBOL:                                   # thesis: φ, θ, ψ
        sym = SYMBOL[rest]
        text = (f"{sym} − {off:g}° forearm rotation: {pos} (+) / {neg} (−)" if off
                else f"{sym} {pos} (+) / {neg} (−)")
    elif off:                                            # ISB forearm rotation
        text = f"forearm rotation ({rest.replace('_', ' ')} − {off:g}°): {pos} (+) / {neg} (−)"
    else:
        text = f"{rest.replace('_', ' ')}: {pos} (+) / {neg} (−)"
    return "\n".join(textwrap.wrap(text, 46))


#: Markers (0-based) each joint's rotations depend on (segment frames, SPEC §6).
JOINT_MARKERS = {"shoulder": (0, 1, 2, 3, 4, 5), "elbow": (2, 3, 4, 5), "wrist": (3, 4, 5, 6)}


def joint_filled(trial, ang, joint: str) -> np.ndarray:
    """(F,) samples whose ``joint`` angles used a gap-filled marker: from the
    per-marker ``filled`` column of points3d.csv where the frames match, else
    the angles' own per-frame flag."""
    filled = getattr(trial, "filled", None)
    if filled is None or not np.array_equal(trial.frames, trial.angle_frames) or joint not in JOINT_MARKERS:
        return np.asarray(ang.filled, bool)
    return np.asarray(filled, bool)[:, list(JOINT_MARKERS[joint])].any(axis=1)


def _with_breaks(t: np.ndarray, y: np.ndarray, gap_factor: float = 1.5):
    """Insert NaN where the time step jumps (unprocessed frames): a gap stays a gap."""
    d = np.diff(t)
    if len(d) == 0:
        return t, y
    step = np.median(d)
    jumps = np.flatnonzero(d > gap_factor * step)
    if not len(jumps):
        return t, y
    t2 = np.insert(t.astype(float), jumps + 1, np.nan)
    y2 = np.insert(y.astype(float), jumps + 1, np.nan)
    return t2, y2


@_with_rc
def angle_figure(trial, corrected: bool = False, size=A4_LANDSCAPE, dpi: float = 100.0) -> Figure:
    """Angle–time graphs of a trial (raw or with the initial deviation subtracted)."""
    ang = trial.angles_corrected if corrected else trial.angles
    skip = unmeasurable(trial)
    if ang is None:
        from app.core.errors import ArmcapError
        raise ArmcapError(f"trial {trial.id} has no corrected angles")
    t = trial.time_s
    fig = new_figure(size, dpi)
    joints = ["shoulder", "elbow", "wrist"]
    axes = fig.subplots(3, 1, sharex=True)
    fig.suptitle(f"Angle–time graphs — {trial.id} ({ang.convention} convention"
                 + (", initial deviation subtracted" if corrected else ", raw") + ")", fontsize=10)
    s, e = trial.window()
    colors = ["#1f77b4", "#d62728", "#2ca02c"]
    for ax, joint in zip(axes, joints):
        cols = [c for c in ang.columns if c.startswith(joint + "_") and c not in skip]
        if joint == "elbow" and ang.convention == "thesis":
            cols = [c for c in cols if c != "elbow_theta"]
        for k, col in enumerate(cols):
            y = ang[col] - CLINICAL.get(col, ("", "", 0.0))[2]
            tt, yy = _with_breaks(t, y)
            ax.plot(tt, yy, "-", color=colors[k % 3], lw=1.3, label=curve_label(col), gid=f"curve:{col}")
        jf = joint_filled(trial, ang, joint)
        for k, col in enumerate(cols):
            y = ang[col] - CLINICAL.get(col, ("", "", 0.0))[2]
            f = jf & np.isfinite(y)
            if f.any():
                ax.plot(t[f], y[f], FILLED_MARKER, color=colors[k % 3], ms=6, mew=1.4, ls="none",
                        gid=f"filled:{col}", label="gap-filled sample" if k == 0 else None)
        miss = ~np.all(np.isfinite(ang.values[:, [ang.columns.index(c) for c in cols]]), axis=1) if cols else []
        for i in np.flatnonzero(miss):
            ax.axvspan(t[i] - 0.5 * _dt(t), t[i] + 0.5 * _dt(t), color="0.85", lw=0, zorder=0)
        if s is not None and e is not None and len(t):
            ax.axvline(t[s], color="0.4", lw=0.7, ls="--")
            ax.axvline(t[e], color="0.4", lw=0.7, ls="--")
        ax.set_ylabel(f"{joint} (deg)")
        ax.set_title(joint, loc="left")
        ax.grid(True, lw=0.3, alpha=0.5)
        ax.axhline(0, color="0.6", lw=0.5)
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[-1].set_xlabel("time (s)")
    not_shown = [" ".join(c.split("_", 1)).replace("psi", "ψ") for c in skip if c in ang.columns]
    fig.text(0.01, 0.005, "dashed lines: task start / end; grey bands: samples with no value (gaps); "
             "× gap-filled samples; forearm rotation = elbow ψ − 90° (pronation +, supination −)"
             + (f"\nnot drawn: {', '.join(not_shown)} (not measurable with this marker set)" if not_shown else ""),
             fontsize=MIN_PT)
    fig.subplots_adjust(left=0.07, right=0.70, bottom=0.1, top=0.91, hspace=0.22)
    return fig


def unmeasurable(trial) -> dict:
    """Columns this trial's marker set cannot measure -> why
    (:func:`app.core.kinematics.angles.unmeasurable_columns`; the arm7 set's wrist ψ)."""
    from types import SimpleNamespace

    from app.core.kinematics.angles import unmeasurable_columns
    ms = (getattr(trial, "meta", None) or {}).get("marker_set")
    if isinstance(ms, dict) and ms.get("angles") is not None:
        return unmeasurable_columns(SimpleNamespace(angles=ms["angles"]))
    return unmeasurable_columns(None) if np.shape(trial.points)[1:2] == (7,) else {}


def _dt(t):
    d = np.diff(t)
    return float(np.median(d)) if len(d) else 0.1


# --------------------------------------------------------------------------
# study range chart
# --------------------------------------------------------------------------
@_with_rc
def range_figure(task_rows: list[dict], size=A4_LANDSCAPE, dpi: float = 100.0, title: str = "",
                 skip=()) -> Figure:
    """Mean min … max (clinical) per rotation and task, beside the normal
    range of motion (grey).  ``task_rows``: :func:`app.core.study.ranges.task_table`."""
    from app.core.report.report_table import JOINT_SYMBOL, task_label
    from app.core.study import ranges as study
    fig = new_figure(size, dpi)
    ax = fig.add_subplot(1, 1, 1)
    cols = [c for c in dict.fromkeys(r["rotation"] for r in task_rows) if c not in skip]
    tasks = list(dict.fromkeys(r["task"] for r in task_rows))
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b"]
    h = 0.8 / max(len(tasks), 1)
    labels = []
    for i, col in enumerate(cols):
        lim = study.normal_limits(col)
        y0 = len(cols) - 1 - i
        if lim:
            ax.barh(y0, lim[1] - lim[0], left=lim[0], height=0.9, color="0.9", zorder=0,
                    label="normal ROM (mean + 2 SD)" if i == 0 else None)
        off = CLINICAL[col][2]
        for k, task in enumerate(tasks):
            r = next((r for r in task_rows if r["rotation"] == col and r["task"] == task), None)
            if r is None or not np.isfinite(r["min_deg_mean"]):
                continue
            lo, hi = r["min_deg_mean"] - off, r["max_deg_mean"] - off
            ax.barh(y0 + 0.4 - h * (k + 0.5), hi - lo, left=lo, height=h * 0.9, color=colors[k % len(colors)],
                    label=task_label(task) if i == 0 else None)
        joint, sym = JOINT_SYMBOL.get(col, ("", col))
        pos, neg, _ = CLINICAL[col]
        labels.append((y0, f"{joint} {sym}\n{pos} + / {neg} −"))
    ax.set_yticks([y for y, _ in labels], [s for _, s in labels])
    ax.axvline(0, color="0.4", lw=0.6)
    ax.set_xlabel("clinical angle (deg)")
    ax.set_title(title or "Mean range per task (min … max over subjects) and the normal range of motion")
    ax.grid(True, axis="x", lw=0.3, alpha=0.5)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower right")
    fig.subplots_adjust(left=0.24, right=0.97, bottom=0.08, top=0.93)
    return fig


# --------------------------------------------------------------------------
# camera synchronisation: correlation score per offset
# --------------------------------------------------------------------------
SYNC_PLOT_SIZE = (5.2, 1.9)      # inches


def sync_scores(evidence: dict) -> tuple[np.ndarray, np.ndarray] | None:
    """(offsets (frames), scores) from a sync evidence dict (``lag_range`` and
    ``scores``), or None when it has none."""
    if not isinstance(evidence, dict):
        return None
    sc, lr = evidence.get("scores"), evidence.get("lag_range")
    if not sc or not lr or len(lr) != 2:
        return None
    lags = np.arange(int(lr[0]), int(lr[0]) + len(sc))
    return lags, np.asarray([np.nan if v is None else v for v in sc], float)


def draw_sync_scores(ax, evidence: dict, offset: int | None = None, camera: int = 2) -> None:
    """Score (motion correlation) against the tried offset, the chosen offset marked."""
    got = sync_scores(evidence)
    if got is None:
        ax.text(0.5, 0.5, "no scores recorded", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
        return
    lags, sc = got
    ax.plot(lags, sc, "-", color="#1f77b4", lw=1.2)
    if offset is not None:
        ax.axvline(offset, color="#c0392b", lw=1.0, ls="--")
        i = np.flatnonzero(lags == offset)
        if len(i) and np.isfinite(sc[i[0]]):
            ax.plot([offset], [sc[i[0]]], "o", color="#c0392b", ms=4)
            ax.text(0.01, 0.97, f"offset {offset:+d} frames, score {sc[i[0]]:.3f}", transform=ax.transAxes,
                    ha="left", va="top", fontsize=MIN_PT, color="#c0392b",
                    bbox=dict(fc="white", ec="none", alpha=0.85, pad=1.5))
    ax.set_xlabel(f"camera {camera} offset (frames)")
    ax.set_ylabel("score")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.set_xlim(lags[0], lags[-1])


@_with_rc
def sync_figure(evidence: dict, offset: int | None = None, camera: int = 2) -> Figure:
    """A small figure of :func:`draw_sync_scores` (for HTML / PNG)."""
    fig = new_figure(SYNC_PLOT_SIZE, 100)
    ax = fig.add_axes([0.12, 0.24, 0.85, 0.7])
    draw_sync_scores(ax, evidence, offset, camera)
    return fig


# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------
def save_figure(fig: Figure, stem, formats=("png",), overwrite: bool = False, dpi: float | None = None) -> list[Path]:
    """Write ``stem.<fmt>`` for each of png / svg / pdf, atomically."""
    from app.core.formats.export import check_targets
    stem = Path(stem)
    bad = [f for f in formats if f not in ("png", "svg", "pdf")]
    if bad:
        from app.core.errors import ArmcapError
        raise ArmcapError(f"unknown figure format(s) {', '.join(bad)}; choose png, svg or pdf")
    paths = [stem.with_name(f"{stem.name}.{f}") for f in formats]
    check_targets(paths, overwrite)
    with matplotlib.rc_context(RC):
        for p, f in zip(paths, formats):
            with atomic_target(p) as tmp:
                fig.savefig(tmp, format=f, dpi=dpi or (PNG_DPI if f == "png" else fig.dpi))
    return paths


def figure_bytes(fig: Figure, fmt: str) -> bytes:
    """The figure drawn as one ``svg`` document, one-page ``pdf`` or ``png`` (at :data:`PNG_DPI`)."""
    b = io.BytesIO()
    with matplotlib.rc_context(RC):
        fig.savefig(b, format=fmt, dpi=PNG_DPI if fmt == "png" else fig.dpi)
    return b.getvalue()


def figure_svg(fig: Figure) -> str:
    """The figure as an SVG document string (text kept as text)."""
    b = io.StringIO()
    with matplotlib.rc_context(RC):
        fig.savefig(b, format="svg")
    s = b.getvalue()
    return s[s.find("<svg"):]


def figure_png(fig: Figure, dpi: float | None = None) -> bytes:
    b = io.BytesIO()
    with matplotlib.rc_context(RC):
        fig.savefig(b, format="png", dpi=dpi or fig.dpi)
    return b.getvalue()
