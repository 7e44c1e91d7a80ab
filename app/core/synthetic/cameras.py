"""Ideal pinhole cameras for synthetic scenes (the thesis geometry by default).

SPEC §1: two cameras, optical axes about 40° apart, about 2 m from the table,
a field of view about 80 × 80 cm; images 640 × 480 here (the thesis digitised
512 × 512).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.calib.dlt import L_from_camera, project_ideal


@dataclass
class SyntheticCamera:
    name: str
    position: np.ndarray      # (3,) mm
    rotation: np.ndarray      # (3, 3) rows: image-u axis, image-v axis (down), optical axis
    f_px: float
    width: int = 640
    height: int = 480

    @property
    def principal_point(self) -> tuple[float, float]:
        return (0.5 * (self.width - 1), 0.5 * (self.height - 1))

    @property
    def L(self) -> np.ndarray:
        return L_from_camera(self.position, self.rotation, self.f_px, self.principal_point)

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """(..., 3) mm -> (..., 2) pixels."""
        return project_ideal(self.L, xyz)

    def depth(self, xyz: np.ndarray) -> np.ndarray:
        return (np.asarray(xyz) - self.position) @ self.rotation[2]


def look_at(position, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation rows (u axis, v axis down, optical axis) of a camera at
    ``position`` looking at ``target`` with world ``up`` up in the image."""
    z = np.asarray(target, float) - np.asarray(position, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, float))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z])


#: Centre of the working volume (mm) the thesis cameras look at.
FIELD_CENTRE = np.array([340.0, 330.0, 300.0])


def thesis_cameras(separation_deg: float = 40.0, distance_mm: float = 2000.0, field_mm: float = 800.0,
                   width: int = 640, height: int = 480, centre=FIELD_CENTRE,
                   bisector_azimuth_deg: float = 45.0, elevation_deg: float = 15.0) -> list[SyntheticCamera]:
    """Two cameras ``separation_deg`` apart about a horizontal bisector, each
    ``distance_mm`` from ``centre``, with a principal distance that makes the
    image width span ``field_mm`` at that distance (80 cm across 640 columns,
    60 cm over 480 rows: the arm's vertical excursion fits with room)."""
    f = 0.5 * width * distance_mm / (0.5 * field_mm)
    cams = []
    for k, sgn in enumerate((-1, 1)):
        az = np.radians(bisector_azimuth_deg + sgn * separation_deg / 2)
        el = np.radians(elevation_deg)
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pos = np.asarray(centre, float) + distance_mm * d
        cams.append(SyntheticCamera(f"camera {k + 1}", pos, look_at(pos, centre), f, width, height))
    return cams
