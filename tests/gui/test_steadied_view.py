"""A frame the frame grabber jolted is drawn steadied: the image moves back by
its reference-marker shift, so that the tracks, blobs and labels (corrected
pixels) sit on what they mark — and the header says so."""
from __future__ import annotations

import cv2
import numpy as np

from app.core.detect.settings import DetectSettings
from app.core.video.source import open_video
from app.widgets.video_view import IMAGE_ORIGIN, VideoView
from app.workbench.frame_loader import FrameLoader

REF = (150.0, 130.0)
BODY = (50.0, 40.0)
JOLT = (3.0, -2.0)                     # frame 1 only


def _frames(folder):
    folder.mkdir()
    for i in range(3):
        img = np.full((160, 200), 10, np.uint8)
        d = JOLT if i == 1 else (0.0, 0.0)
        for u, v in (REF, BODY):
            cv2.circle(img, (int(u + d[0]), int(v + d[1])), 5, 230, -1)
        cv2.imwrite(str(folder / f"f{i:03d}.png"), img)
    return folder


def test_a_jolted_frame_is_steadied_and_its_blobs_sit_on_the_image(qtbot, tmp_path):
    src = open_video(_frames(tmp_path / "frames"))
    loader = FrameLoader(src)
    view = VideoView(0)
    qtbot.addWidget(view)
    try:
        view.set_loader(loader)
        view.set_detect_settings(DetectSettings(use_reference=True, reference_uv=REF, min_roundness=0.0))
        view.set_overlay("blobs", True)
        for own, want in ((0, (0.0, 0.0)), (1, JOLT), (2, (0.0, 0.0))):
            view.show_frame(own)
            qtbot.waitUntil(lambda: view.shown == own and view.blobs is not None, timeout=5000)
            assert np.allclose(view.shift, want, atol=1e-6)
            pos = view.image.pos()
            assert np.allclose((pos.x(), pos.y()), np.subtract(IMAGE_ORIGIN, want), atol=1e-6)
            assert ("steadied" in view.header.text()) == (own == 1)
            # the body blob, in corrected pixels, is where the (moved) image shows it
            blob = view.blobs[np.argmin(np.hypot(*(view.blobs - BODY).T))]
            assert np.allclose(blob, BODY, atol=0.05)
            scene_of_image_blob = np.add(np.add(BODY, want), np.subtract((pos.x(), pos.y()), IMAGE_ORIGIN))
            assert np.allclose(scene_of_image_blob, blob, atol=0.05)
    finally:
        loader.close()
        src.close()
