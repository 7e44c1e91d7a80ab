"""Joint-angle trajectories for the study's tasks (drinking, fork, spoon) and
the standard position, with subject variation.

Each task is a sequence of key postures joined by minimum-jerk transitions,
preceded by the sync event of SPEC §1 (the hand moved rapidly up and down;
the frame where it returns is frame 0 of the take).  Postures stay inside the
thesis's measured ranges (Table 4.9) so that results look like the study's.
"""
from __future__ import annotations

import numpy as np

from app.core.synthetic.arm import Motion, Subject

TASKS = ("drinking", "fork", "spoon")
#: Tasks beyond the study's three (not in the demo study): combing the hair
#: (hand above and behind the head; the cameras must frame higher than the demo's), and combing the
#: back of the head (the hand higher and further back, the strokes reaching down behind the head).
EXTRA_TASKS = ("combing", "combing_back")

# Posture: shoulder φ θ ψ, elbow φ ψ, wrist φ θ (degrees, thesis convention)
REST = np.array([10.0, -8.0, 8.0, 80.0, 95.0, -10.0, 5.0])
POSTURES = {
    "drinking": [  # reach to cup, grasp, lift to mouth, tilt, back, release
        (0.55, np.array([22.0, -12.0, 12.0, 72.0, 88.0, -25.0, 8.0])),
        (0.25, np.array([24.0, -12.0, 13.0, 74.0, 88.0, -28.0, 8.0])),
        (0.65, np.array([40.0, -26.0, 22.0, 128.0, 75.0, -30.0, 12.0])),
        (0.35, np.array([44.0, -28.0, 24.0, 130.0, 70.0, -34.0, 14.0])),
        (0.55, np.array([23.0, -12.0, 12.0, 74.0, 88.0, -25.0, 8.0])),
        (0.35, REST),
    ],
    "fork": [
        (0.45, np.array([15.0, -10.0, 15.0, 78.0, 128.0, 5.0, 12.0])),
        (0.30, np.array([16.0, -10.0, 16.0, 76.0, 130.0, 8.0, 14.0])),
        (0.60, np.array([35.0, -24.0, 24.0, 126.0, 110.0, -20.0, 15.0])),
        (0.25, np.array([36.0, -25.0, 25.0, 128.0, 108.0, -22.0, 15.0])),
        (0.55, np.array([16.0, -10.0, 15.0, 78.0, 126.0, 5.0, 12.0])),
        (0.35, REST),
    ],
    "spoon": [
        (0.45, np.array([14.0, -9.0, 10.0, 80.0, 70.0, -5.0, 10.0])),
        (0.30, np.array([15.0, -9.0, 11.0, 78.0, 66.0, -8.0, 12.0])),
        (0.65, np.array([38.0, -22.0, 20.0, 127.0, 32.0, -28.0, 6.0])),
        (0.25, np.array([39.0, -23.0, 21.0, 129.0, 30.0, -30.0, 5.0])),
        (0.55, np.array([15.0, -9.0, 11.0, 80.0, 68.0, -6.0, 10.0])),
        (0.35, REST),
    ],
    "combing": [  # raise the hand over the head, two strokes from the front of the head to behind it, down
        (0.70, np.array([125.0, -25.0, 15.0, 115.0, 80.0, 0.0, 5.0])),
        (0.45, np.array([155.0, -28.0, 48.0, 102.0, 80.0, -10.0, 5.0])),
        (0.40, np.array([128.0, -25.0, 18.0, 113.0, 80.0, 0.0, 5.0])),
        (0.45, np.array([155.0, -28.0, 48.0, 102.0, 80.0, -10.0, 5.0])),
        (0.70, REST),
    ],
    "combing_back": [  # the hand high over the crown, two strokes from the crown down the back of the head
        (0.75, np.array([155.0, -35.0, 30.0, 95.0, 80.0, 0.0, 5.0])),
        (0.45, np.array([160.0, -40.0, 75.0, 100.0, 78.0, -15.0, 8.0])),
        (0.40, np.array([155.0, -35.0, 30.0, 95.0, 80.0, 0.0, 5.0])),
        (0.45, np.array([160.0, -40.0, 75.0, 100.0, 78.0, -15.0, 8.0])),
        (0.75, REST),
    ],
}

SYNC_S = 0.6      # duration of the sync jerk before frame 0
LEAD_S = 0.3      # still time at rest after the sync event, before the task


def min_jerk(s: np.ndarray) -> np.ndarray:
    s = np.clip(s, 0.0, 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s)


def _keyframe_curve(t: np.ndarray, keys: list[tuple[float, np.ndarray]], start: np.ndarray) -> np.ndarray:
    out = np.repeat(start[None, :], len(t), axis=0)
    t0 = 0.0
    prev = start
    for dur, pose in keys:
        s = min_jerk((t - t0) / dur)[:, None]
        active = t >= t0
        out[active] = (prev + (pose - prev) * s)[active]
        t0 += dur
        prev = pose
    return out


def task_motion(task: str, subject: Subject, fps: float = 30.0, rng: np.random.Generator | None = None,
                with_sync: bool = True, body_forward: bool = False, sync_deg: float = 35.0,
                sync_s: float = SYNC_S) -> Motion:
    """A take of ``task`` by ``subject`` at ``fps``.

    Frame numbering: frame ``events['sync']`` is where the hand returns from
    the sync jerk (frame 0 of the thesis's takes); ``events['start']`` and
    ``events['end']`` bracket the task (performance time = their difference).
    ``sync_deg``: peak elbow flexion of the sync jerk (two up-and-down cycles
    in ``sync_s`` seconds); the defaults are the demo's.
    """
    if task not in POSTURES:
        from app.core.errors import ArmcapError
        raise ArmcapError(f"unknown task '{task}'; choose {', '.join(TASKS + EXTRA_TASKS)}")
    rng = rng or np.random.default_rng(0)
    keys = [(dur / subject.speed, REST + (pose - REST) * subject.amplitude) for dur, pose in POSTURES[task]]
    task_s = sum(d for d, _ in keys)
    pre = (sync_s if with_sync else 0.0) + LEAD_S
    total = pre + task_s + 0.3
    n = int(round(total * fps))
    t = np.arange(n) / fps
    curve = _keyframe_curve(t - pre, keys, REST)
    if with_sync:
        # rapid hand up-and-down: elbow flexion bump, ~2 cycles, ending at sync_s
        ts = t / sync_s
        bump = np.where(ts < 1.0, np.sin(np.pi * 2 * ts) ** 2 * sync_deg, 0.0)
        curve[:, 3] += bump
    # small physiological wobble, smooth
    wob = np.cumsum(rng.normal(0, 0.05, size=curve.shape), axis=0)
    wob -= np.linspace(0, 1, n)[:, None] * wob[-1]
    curve += wob
    trunk = np.zeros((n, 3))
    shift = np.zeros((n, 3))
    if body_forward:
        lean = _keyframe_curve(t - pre, [(task_s * 0.45, np.array([8.0])), (task_s * 0.55, np.array([0.0]))],
                               np.array([0.0]))[:, 0]
        trunk[:, 0] = -lean * 0.0
        trunk[:, 1] = 0.0
        shift[:, 1] = lean * 6.0  # mm forward per degree of lean
    events = {"start": int(round(pre * fps)), "end": int(round((pre + task_s) * fps))}
    if with_sync:
        events["sync"] = int(round(sync_s * fps))
    return Motion(fps=fps, trunk=trunk, trunk_shift=shift, shoulder=curve[:, 0:3], elbow=curve[:, 3:5],
                  wrist=curve[:, 5:7], events=events)


def standard_motion(subject: Subject, seconds: float = 2.0, fps: float = 30.0,
                    rng: np.random.Generator | None = None) -> Motion:
    """The standard position (elbow 90° flexed, forearm neutral, all else 0)
    held for ``seconds``, with the subject's own bias and a slight tremor."""
    rng = rng or np.random.default_rng(1)
    n = int(round(seconds * fps))
    cols = ["shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow_phi", "elbow_psi", "wrist_phi", "wrist_theta"]
    nominal = np.array([0.0, 0.0, 0.0, 90.0, 90.0, 0.0, 0.0])
    bias = np.array([subject.standard_bias_deg.get(c, 0.0) for c in cols])
    curve = nominal + bias + rng.normal(0, 0.15, size=(n, 7))
    return Motion(fps=fps, trunk=np.zeros((n, 3)), trunk_shift=np.zeros((n, 3)), shoulder=curve[:, 0:3],
                  elbow=curve[:, 3:5], wrist=curve[:, 5:7], events={"start": 0, "end": n - 1})


def make_subjects(n: int, seed: int = 7) -> list[Subject]:
    """``n`` subjects with varied segment lengths, speed and amplitude."""
    rng = np.random.default_rng(seed)
    subs = []
    for i in range(n):
        k = rng.uniform(0.9, 1.1)
        subs.append(Subject(
            name=f"S{i + 1:02d}",
            upper_arm_mm=300.0 * k, forearm_mm=260.0 * k, hand_mm=80.0 * rng.uniform(0.9, 1.1),
            wrist_width_mm=110.0,
            shoulder_xyz_mm=(350.0 + rng.uniform(-20, 20), 150.0 + rng.uniform(-20, 20), 450.0 + rng.uniform(-15, 15)),
            standard_bias_deg={"elbow_phi": float(rng.uniform(-8, 8)), "elbow_psi": float(rng.uniform(-6, 6)),
                               "shoulder_phi": float(rng.uniform(-4, 4)), "wrist_phi": float(rng.uniform(-5, 5))},
            speed=float(rng.uniform(0.85, 1.15)), amplitude=float(rng.uniform(0.9, 1.1)),
        ))
    return subs
