"""A rendered field take (app.core.synthetic.field) ready for ``armcap process``: its
calibrations from the control points, and the process arguments for two small markers."""
from __future__ import annotations

import numpy as np


def field_take(folder, seed: int = 5, **kw):
    """Render into ``folder``; returns (take dict, the process arguments up to the output)."""
    from app.core.calib.calibration import calibrate
    from app.core.synthetic.field import render_field_take

    take = render_field_take(folder, seed=seed, **kw)
    truth = np.load(folder / "truth.npz")
    names = [f"c{i}" for i in range(len(truth["control_xyz_mm"]))]
    for c in (1, 2):
        calibrate(names, truth["control_xyz_mm"], truth[f"control_img_uv{c}_px"]).save(folder / f"cal{c}.json")
    vids = sorted(p for p in folder.iterdir() if p.stem in ("camera1", "camera2"))
    args = ["process", "--calibration", str(folder / "cal1.json"), str(folder / "cal2.json"), "--video",
            *map(str, vids), "--seeds", str(folder / "seeds.csv")]
    return take, args
