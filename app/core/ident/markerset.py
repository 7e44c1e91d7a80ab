"""Marker-set models: what the identification may assume about a set of markers.

One small JSON file per marker set (``app/resources/markersets/*.json``, or
any file given with ``--marker-set``), in the spirit of QTM's AIM models and
Vicon's labelling skeletons::

    {"kind": "armcap.markerset", "schema_version": 1, "name": "arm7",
     "markers": ["trunk 1", ..., "hand"],            # names, numbered 1..N
     "segments": {"forearm": [4, 5, 6], ...},        # markers on one rigid body
     "rigid_tolerance": 0.12,                        # relative change that doubts a label
     "triangles": [[4, 5, 6], ...],                  # orientation must turn smoothly
     "max_turn_deg_per_s": 1200,                     # plausible angular speed of a segment
     "angles": "arm7" | null,                        # joint angles defined by the set
     "joint_ranges_deg": {"elbow_phi": [-10, 170], ...},
     "side": "right" | "left",                       # the body side the set is worn on
     "nominal_mm": {"3-4": [300, 220, 400], ...},    # rigid pair: nominal, lowest, highest (adults of any size)
     "nominal_sd": 0.12,                             # a distance's spread once the subject's size is taken out
     "scale_range": [0.75, 1.3],                     # the subject's size, times the nominal
     "handedness": [{"triangle": [4, 5, 6], "reference": [3, 4, 7], "sign": 1}],
     "above": [[1, 2], ...]}                         # marker a higher (Z) than marker b on the identified frames

While tracking, the rigid distances are measured from the seeds of each
take (a subject's own dimensions).  The nominal distances, the handedness
and ``above`` are what the automatic identification (:mod:`.auto`) scores a
labelling of the first frames against when the subject has no template.  A set
without segments (``MarkerSet.unnamed(n)``) is tracked and reconstructed
with the camera cross-checks only.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path

from app.core.errors import ArmcapError

RESOURCE_DIR = Path(__file__).resolve().parent.parent.parent / "resources" / "markersets"
MIN_MARKERS, MAX_MARKERS = 1, 64


@dataclass(frozen=True)
class MarkerSet:
    name: str
    markers: tuple[str, ...]
    segments: dict = field(default_factory=dict)        # name -> tuple of 1-based marker numbers
    rigid_tolerance: float = 0.12
    triangles: tuple[tuple[int, int, int], ...] = ()
    max_turn_deg_per_s: float = 1200.0
    angles: str | None = None
    joint_ranges_deg: dict = field(default_factory=dict)
    side: str = "right"
    nominal_mm: dict = field(default_factory=dict)      # (a, b) 1-based -> (nominal, lo, hi) mm
    nominal_sd: float = 0.12
    scale_range: tuple[float, float] = (0.75, 1.3)
    handedness: tuple = ()                               # ((triangle (3,), reference (3,), sign), ...)
    above: tuple[tuple[int, int], ...] = ()
    source: str = ""

    @property
    def n(self) -> int:
        return len(self.markers)

    @property
    def has_angles(self) -> bool:
        return self.angles == "arm7"

    def rigid_pairs(self) -> tuple[tuple[int, int], ...]:
        """1-based marker pairs that share a segment, each once, sorted."""
        pairs = set()
        for ms in self.segments.values():
            for a, b in itertools.combinations(sorted(ms), 2):
                pairs.add((a, b))
        return tuple(sorted(pairs))

    def neighbours(self, m: int) -> set[int]:
        """0-based markers that share a segment with 0-based marker ``m``."""
        out = set()
        for ms in self.segments.values():
            if m + 1 in ms:
                out |= {x - 1 for x in ms}
        out.discard(m)
        return out

    def to_dict(self) -> dict:
        return {"kind": "armcap.markerset", "schema_version": 1, "name": self.name, "markers": list(self.markers),
                "segments": {k: list(v) for k, v in self.segments.items()},
                "rigid_tolerance": self.rigid_tolerance, "triangles": [list(t) for t in self.triangles],
                "max_turn_deg_per_s": self.max_turn_deg_per_s, "angles": self.angles,
                "joint_ranges_deg": {k: list(v) for k, v in self.joint_ranges_deg.items()},
                "side": self.side, "nominal_mm": {f"{a}-{b}": list(v) for (a, b), v in self.nominal_mm.items()},
                "nominal_sd": self.nominal_sd, "scale_range": list(self.scale_range),
                "handedness": [{"triangle": list(t), "reference": list(r), "sign": s} for t, r, s in self.handedness],
                "above": [list(p) for p in self.above]}

    @classmethod
    def unnamed(cls, n: int) -> "MarkerSet":
        """``n`` markers numbered 1..n, no segments, no angles (``--markers N``)."""
        if not MIN_MARKERS <= int(n) <= MAX_MARKERS:
            raise ArmcapError(f"--markers {n}: give a number of markers from {MIN_MARKERS} to {MAX_MARKERS}")
        return cls(name=f"unnamed{int(n)}", markers=tuple(str(i) for i in range(1, int(n) + 1)),
                   source=f"--markers {int(n)}")

    @classmethod
    def from_dict(cls, d: dict, source: str = "") -> "MarkerSet":
        where = source or "marker set"

        def bad(why):
            raise ArmcapError(f"{where}: {why}")

        if not isinstance(d, dict) or d.get("kind") != "armcap.markerset":
            bad("not an armcap marker-set file (its 'kind' must be 'armcap.markerset')")
        names = d.get("markers")
        if not isinstance(names, list) or not all(isinstance(x, str) and x for x in names):
            bad("'markers' must be a list of marker names")
        n = len(names)
        if not MIN_MARKERS <= n <= MAX_MARKERS:
            bad(f"{n} markers; a set has {MIN_MARKERS} to {MAX_MARKERS}")
        if len(set(names)) != n:
            bad("marker names must be distinct")

        def numbers(v, what, size=None):
            if not isinstance(v, list) or not all(isinstance(x, int) and not isinstance(x, bool) for x in v):
                bad(f"{what} must be a list of marker numbers 1..{n}")
            if any(not 1 <= x <= n for x in v):
                bad(f"{what} names a marker outside 1..{n}")
            if len(set(v)) != len(v):
                bad(f"{what} names a marker twice")
            if size is not None and len(v) != size:
                bad(f"{what} must name {size} markers")
            return tuple(v)

        segs = d.get("segments", {}) or {}
        if not isinstance(segs, dict):
            bad("'segments' must map segment names to marker lists")
        segments = {str(k): numbers(v, f"segment '{k}'") for k, v in segs.items()}
        for k, v in segments.items():
            if len(v) < 2:
                bad(f"segment '{k}' needs at least two markers")
        tris = tuple(numbers(t, "a triangle", 3) for t in (d.get("triangles") or []))
        try:
            tol = float(d.get("rigid_tolerance", 0.12))
            turn = float(d.get("max_turn_deg_per_s", 1200.0))
        except (TypeError, ValueError):
            bad("'rigid_tolerance' and 'max_turn_deg_per_s' must be numbers")
        if not 0 < tol < 1:
            bad(f"rigid_tolerance {tol} must lie between 0 and 1 (a fraction of the seeded length)")
        if not turn > 0:
            bad(f"max_turn_deg_per_s {turn} must be positive")
        angles = d.get("angles")
        if angles not in (None, "arm7"):
            bad(f"angles '{angles}' is not known (null or 'arm7')")
        if angles == "arm7" and n != 7:
            bad("the arm7 angles need exactly 7 markers")
        ranges = d.get("joint_ranges_deg", {}) or {}
        side = d.get("side", "right")
        if side not in ("right", "left"):
            bad(f"side '{side}' must be 'right' or 'left'")
        rigid = {p for ms in segments.values() for p in itertools.combinations(sorted(ms), 2)}
        nominal = {}
        for key, v in (d.get("nominal_mm", {}) or {}).items():
            try:
                a, b = sorted(int(x) for x in str(key).split("-"))
                nom, lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                bad(f"nominal_mm '{key}': give \"a-b\": [nominal, lowest, highest] in mm")
            if (a, b) not in rigid:
                bad(f"nominal_mm '{key}': markers {a} and {b} do not share a segment")
            if not 0 < lo <= nom <= hi:
                bad(f"nominal_mm '{key}': need 0 < lowest <= nominal <= highest, got {[nom, lo, hi]}")
            nominal[(a, b)] = (nom, lo, hi)
        try:
            nsd = float(d.get("nominal_sd", 0.12))
            srange = tuple(float(x) for x in d.get("scale_range", (0.75, 1.3)))
        except (TypeError, ValueError):
            bad("'nominal_sd' must be a number and 'scale_range' two numbers")
        if not nsd > 0 or len(srange) != 2 or not 0 < srange[0] <= 1 <= srange[1]:
            bad("'nominal_sd' must be positive and 'scale_range' [lowest <= 1, highest >= 1]")
        hand = []
        for h in d.get("handedness", []) or []:
            if not isinstance(h, dict) or h.get("sign") not in (1, -1):
                bad("a handedness entry is {\"triangle\": [a, b, c], \"reference\": [d, e, f], \"sign\": 1 or -1}")
            hand.append((numbers(h.get("triangle"), "a handedness triangle", 3),
                         numbers(h.get("reference"), "a handedness reference", 3), int(h["sign"])))
        above = tuple(numbers(p, "an 'above' pair", 2) for p in (d.get("above") or []))
        return cls(name=str(d.get("name") or Path(source).stem or "markerset"), markers=tuple(names),
                   segments=segments, rigid_tolerance=tol, triangles=tris, max_turn_deg_per_s=turn,
                   angles=angles, joint_ranges_deg={k: tuple(map(float, v)) for k, v in ranges.items()},
                   side=side, nominal_mm=nominal, nominal_sd=nsd, scale_range=srange, handedness=tuple(hand),
                   above=above, source=source)

    @classmethod
    def load(cls, path) -> "MarkerSet":
        from app.core.files.jsonio import read_json

        p = Path(path)
        if not p.exists() and not p.suffix and (RESOURCE_DIR / f"{p.name}.json").exists():
            p = RESOURCE_DIR / f"{p.name}.json"          # a bundled set by name: 'arm7', 'leg2'
        return cls.from_dict(read_json(p, what="marker set"), source=str(p))


def bundled() -> list[str]:
    """Names of the bundled marker sets."""
    return sorted(p.stem for p in RESOURCE_DIR.glob("*.json"))


def default_set() -> MarkerSet:
    """The thesis's seven-marker arm."""
    return MarkerSet.load(RESOURCE_DIR / "arm7.json")


def resolve(marker_set=None, markers: int | None = None) -> MarkerSet:
    """The marker set from ``--marker-set`` (file or bundled name) or ``--markers N``; arm7 by default."""
    if marker_set is not None and markers is not None:
        ms = marker_set if isinstance(marker_set, MarkerSet) else MarkerSet.load(marker_set)
        if ms.n != int(markers):
            raise ArmcapError(f"--markers {markers} but the marker set '{ms.name}' has {ms.n} markers; give one of them")
        return ms
    if isinstance(marker_set, MarkerSet):
        return marker_set
    if marker_set is not None:
        return MarkerSet.load(marker_set)
    if markers is not None:
        return MarkerSet.unnamed(int(markers))
    return default_set()
