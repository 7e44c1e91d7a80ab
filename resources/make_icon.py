"""Draw the armcap application icon: an arm's stick figure (shoulder →
elbow → wrist → hand, the thesis's markers as rings) seen by two camera
frusta, on a dark rounded square.  Writes armcap.svg (the source) and
armcap.png (256 × 256, rendered from the same drawing with matplotlib).

    python resources/make_icon.py
"""
from __future__ import annotations

from pathlib import Path

HERE = Path(__file__).resolve().parent
BG, ARM, RING, CAM = "#1d2b3a", "#f2f2f2", "#ffb000", "#4fc3f7"
# the arm in a 256-unit box (y down): shoulder, elbow, wrist, hand
ARM_PTS = [(70, 92), (118, 176), (186, 138), (214, 96)]
RINGS = [(70, 92), (118, 176), (178, 128), (194, 148), (214, 96)]
CAMS = [((34, 222), (58, 190), (80, 214)), ((222, 222), (176, 214), (198, 190))]   # apex, two corners


def svg() -> str:
    arm = " ".join(f"{x},{y}" for x, y in ARM_PTS)
    rings = "".join(f'<circle cx="{x}" cy="{y}" r="11" fill="none" stroke="{RING}" stroke-width="7"/>'
                    for x, y in RINGS)
    cams = "".join(f'<polygon points="{a[0]},{a[1]} {b[0]},{b[1]} {c[0]},{c[1]}" fill="{CAM}" opacity="0.9"/>'
                   for a, b, c in CAMS)
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="256" height="256" viewBox="0 0 256 256">'
            f'<title>armcap</title><rect x="8" y="8" width="240" height="240" rx="44" fill="{BG}"/>'
            f'{cams}<polyline points="{arm}" fill="none" stroke="{ARM}" stroke-width="14" '
            f'stroke-linecap="round" stroke-linejoin="round"/>{rings}</svg>\n')


def png(path: Path, size: int = 256) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, FancyBboxPatch, Polygon

    fig = Figure(figsize=(size / 100, size / 100), dpi=100)
    FigureCanvasAgg(fig)
    fig.patch.set_alpha(0)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.set_xlim(0, 256)
    ax.set_ylim(256, 0)
    ax.set_axis_off()
    k = size / 256 * 72 / 100             # svg units -> points at this size
    ax.add_patch(FancyBboxPatch((8 + 44, 8 + 44), 240 - 88, 240 - 88, boxstyle="round,pad=44", fc=BG, ec="none"))
    for a, b, c in CAMS:
        ax.add_patch(Polygon([a, b, c], closed=True, fc=CAM, ec="none", alpha=0.9))
    xs, ys = zip(*ARM_PTS)
    ax.plot(xs, ys, color=ARM, lw=14 * k, solid_capstyle="round", solid_joinstyle="round")
    for x, y in RINGS:
        ax.add_patch(Circle((x, y), 11, fc="none", ec=RING, lw=7 * k))
    fig.savefig(path, dpi=100, transparent=True)


if __name__ == "__main__":
    (HERE / "armcap.svg").write_text(svg())
    png(HERE / "armcap.png")
    print(f"wrote {HERE / 'armcap.svg'} and {HERE / 'armcap.png'}")
