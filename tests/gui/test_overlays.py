"""Overlay labels never overlap each other, a marker ring or the stick (every frame of the demo's takes),
and the marker palette reads on dark video.

The demo's takes are rebuilt without rendering: each take's motion exactly as
:mod:`app.core.synthetic.demo` makes it (same seeds), its seven markers
projected into the demo's two cameras — the image positions the workbench
draws its overlays at.
"""
from __future__ import annotations

import numpy as np
import pytest

from app.core.kinematics.markers import wrist_point
from app.core.synthetic import demo as demo_mod
from app.core.synthetic.arm import markers_from_angles
from app.core.synthetic.motions import make_subjects, task_motion
from app.workbench.label_placement import collisions, label_size, label_text, place_labels
from app.workbench.overlays import LABEL_BOX_RGBA, MARKER_COLOURS, contrast_ratio

#: the video views' scale, screen px per image px (the 1600 x 960 window shows 640 x 480 at about this size)
VIEW_SCALE = 0.75


def demo_takes(n_subjects: int = 3, seed: int = 0, fps: float = 30.0):
    """(take id, [uv camera 1, uv camera 2] (F, 7, 2) px) of every demo take, from the demo's own recipe."""
    cams = demo_mod.demo_cameras()
    for spec in demo_mod._plan(make_subjects(n_subjects, seed), 1):
        ss = np.random.SeedSequence([seed, spec.subject_index, demo_mod.TASK_CODES[spec.task], spec.trial])
        r_motion = np.random.default_rng(ss.spawn(5)[0])
        if spec.task == "standard":
            motion = demo_mod._standard_with_sync(spec.subject, fps, r_motion)
        else:
            motion = task_motion(spec.base_task, spec.subject, fps=fps, rng=r_motion)
            if spec.task == "occlusion":
                motion, _c, _f = demo_mod._close_pass_motion(spec.subject, motion, cams)
        P = markers_from_angles(spec.subject, demo_mod._pad_motion(motion, demo_mod.PRE_ROLL))
        yield spec.id, [cam.project(P) for cam in cams]


def _check_frame(uv: np.ndarray, residual: np.ndarray, scale: float, recheck: bool = True) -> list[str]:
    """Place the labels of one frame as the view does; the collisions left (empty: none).  The
    placement's own ``overlaps`` (each label's cost against the rings, the stick, the edges and
    every label placed before it) must be 0; ``recheck`` measures the finished layout again."""
    centres = uv * scale
    sizes = np.array([label_size(label_text(m, residual[m])) for m in range(len(uv))])
    stick = np.stack([uv[2], uv[3], wrist_point(uv[None], 1 / 3)[0], uv[6]]) * scale
    bounds = (0.0, 0.0, 640 * scale, 480 * scale)
    pl = place_labels(centres, sizes, lines=[stick], bounds=bounds)
    left = collisions(pl, centres, lines=[stick], bounds=bounds) if recheck else pl.overlaps
    return [f"label {m + 1} collides (cost {left[m]:.0f})" for m in np.flatnonzero(left > 0)]


@pytest.mark.slow
def test_labels_never_collide_in_any_demo_frame(scale=VIEW_SCALE):
    residual = np.full(7, 0.01)               # "5  0.01 px": the longest label the window draws
    checked, failures = 0, []
    for tid, per_cam in demo_takes():
        for c, uv in enumerate(per_cam):
            for f in range(len(uv)):
                for msg in _check_frame(uv[f], residual, scale, recheck=f % 5 == 0):
                    failures.append(f"{tid} camera {c + 1} frame {f}: {msg}")
                checked += 1
    assert checked > 2000
    assert not failures, f"{len(failures)} collisions, e.g. {failures[:5]}"


def test_placement_moves_a_label_off_a_neighbour_and_the_stick():
    # two markers 10 px apart on a horizontal stick: the first choice (right of the marker) is taken
    # by the stick and the neighbour, so both labels go elsewhere, apart
    uv = np.array([[100.0, 100.0], [110.0, 100.0]])
    sizes = np.array([label_size("5  0.00 px"), label_size("7  0.01 px")])
    pl = place_labels(uv, sizes, lines=[np.array([[50.0, 100.0], [200.0, 100.0]])], bounds=(0, 0, 400, 300))
    a, b = pl.boxes
    assert not (a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])
    for box in pl.boxes:                       # neither label on the stick line (y = 100)
        assert box[3] < 100 or box[1] > 100
    assert (pl.overlaps == 0).all()


def test_palette_reads_on_dark_video_and_in_the_label_boxes():
    box = "#{:02x}{:02x}{:02x}".format(*LABEL_BOX_RGBA[:3])
    for m, colour in enumerate(MARKER_COLOURS):
        assert contrast_ratio(colour, "#000000") >= 6.0, f"marker {m + 1} {colour} is too dark on black"
        assert contrast_ratio(colour, box) >= 6.0
    assert len(set(MARKER_COLOURS)) == len(MARKER_COLOURS)


def test_window_places_labels_clear_of_each_other_rings_and_stick(qtbot, window, study_src):
    """In the window (the real font's label sizes, the views' own scale) over a stretch of the
    fixture take: every label free, every marker a ring (no fill) with a dark edge."""
    from tests.gui.conftest import open_and_wait
    win = open_and_wait(qtbot, window, study_src, frame=30)
    for f in (30, 45, 60):
        win.state.set_frame(f)
        qtbot.waitUntil(lambda: win.frames_ready(), timeout=5000)
        for v in win.views:
            pl = v.placement
            assert pl is not None and np.isfinite(pl.boxes).all(axis=1).sum() == 7
            s = 1.0 / v.vb.viewPixelSize()[0]
            ov = v._overlay
            left = collisions(pl, ov.uv * s, lines=[ov.stick * s])
            assert (left == 0).all(), (f, v.camera, left)
            brushes = {p.brush().color().alpha() for p in v.marker_item.points()}
            assert brushes == {0}
            assert len(v.marker_edge.data) == len(v.marker_item.data) == 7
            # on light video every ring reads by its dark edge, wider than the ring
            for edge, ring in zip(v.marker_edge.points(), v.marker_item.points()):
                c = edge.pen().color()
                assert max(c.red(), c.green(), c.blue()) < 40 and edge.pen().widthF() > ring.pen().widthF() + 1
