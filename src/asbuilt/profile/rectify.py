"""Edge points from pixels to the table (mat) plane, each on the face it belongs to.

A prism of thickness ``t`` lying on the table is seen (central projection) as the union of its top
face (``z = t``) and its bottom face (``z = 0``) swept between them. At a silhouette point whose
outward normal (away from the material) points away from the camera's nadir ``N`` the edge seen
is the top face's; where it points towards ``N`` the bottom face's edge is seen (the near wall
hides the top edge, or, inside a hole, the far wall's foot is what bounds the opening). Where the
normal is perpendicular to the direction from ``N`` both give the same boundary to first order.
Each point is therefore intersected with the plane ``z = t`` or ``z = 0`` accordingly; for
``t = 0`` (a flat part, or thickness unknown) every point lies on the table.
"""

from __future__ import annotations

import numpy as np

from asbuilt.calibrate.plane import PlaneMapping

__all__ = ["ring_to_mm"]


def ring_to_mm(points_px: np.ndarray, normals: np.ndarray, mapping: PlaneMapping, thickness_mm: float = 0.0
               ) -> tuple[np.ndarray, np.ndarray]:
    """Edge points (N, 2) px with outward normals -> ``(points (N, 2) mm, on_top (N,) bool)``."""
    pts = np.asarray(points_px, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return np.zeros((0, 2)), np.zeros(0, bool)
    if thickness_mm <= 0.0:
        return mapping.to_plane(pts, 0.0), np.zeros(len(pts), bool)
    top = mapping.to_plane(pts, thickness_mm)
    ahead = mapping.to_plane(pts + 0.5 * np.asarray(normals, dtype=np.float64), thickness_mm)
    n_mm = ahead - top
    radial = top - mapping.camera_center_mm[:2]
    on_top = np.sum(n_mm * radial, axis=1) >= 0.0
    bottom = mapping.to_plane(pts, 0.0)
    return np.where(on_top[:, None], top, bottom), on_top
