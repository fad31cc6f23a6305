"""CAD parts and synthetic scans for the registration tests and benchmark (trimesh, seeded)."""

from __future__ import annotations

import numpy as np
import trimesh

from asbuilt import Mesh, Rigid3
from asbuilt.register import MeshSurface


def box() -> Mesh:
    """80 x 50 x 30 mm box centred at the origin (4 proper symmetries)."""
    return Mesh.from_trimesh(trimesh.creation.box((80.0, 50.0, 30.0)))


def cube() -> Mesh:
    """40 mm cube (24 proper symmetries)."""
    return Mesh.from_trimesh(trimesh.creation.box((40.0, 40.0, 40.0)))


def cylinder() -> Mesh:
    """Cylinder r = 20 mm, h = 60 mm, 64 facets (symmetric about its axis)."""
    return Mesh.from_trimesh(trimesh.creation.cylinder(radius=20.0, height=60.0, sections=64))


def l_bracket() -> Mesh:
    """An L profile with unequal legs (60 x 40 mm, 8 mm thick) extruded 30 mm: no proper symmetry."""
    a = trimesh.creation.box((60.0, 8.0, 30.0), trimesh.transformations.translation_matrix((30.0, 4.0, 15.0)))
    b = trimesh.creation.box((8.0, 40.0, 30.0), trimesh.transformations.translation_matrix((4.0, 20.0, 15.0)))
    return Mesh.from_trimesh(trimesh.boolean.union([a, b], engine="manifold"))


def plate_with_holes() -> Mesh:
    """100 x 60 x 8 mm plate with three through holes of different sizes at asymmetric places."""
    plate = trimesh.creation.box((100.0, 60.0, 8.0))
    holes = [
        trimesh.creation.cylinder(radius=r, height=20.0, sections=48,
                                  transform=trimesh.transformations.translation_matrix((x, y, 0.0)))
        for x, y, r in ((-30.0, 12.0, 8.0), (25.0, -15.0, 5.0), (35.0, 18.0, 3.5))
    ]
    return Mesh.from_trimesh(trimesh.boolean.difference([plate, *holes], engine="manifold"))


def sample(cad: Mesh, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Area-uniform points and outward normals on the CAD surface (CAD frame, mm)."""
    return MeshSurface(cad).sample(count, rng)


def partial(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Mask of the points a sensor above the part sees: normals facing +z or sideways (not down)."""
    return normals[:, 2] > -0.1


def bump(
    points: np.ndarray, normals: np.ndarray, *, share: float, height_mm: float, rng: np.random.Generator
) -> np.ndarray:
    """Points moved along their normals by a raised-cosine bump covering ``share`` of the points.

    The bump is centred on a random point; its radius is the distance that holds ``share`` of the
    points. Positive ``height_mm`` is excess material, negative a dent.
    """
    centre = points[rng.integers(points.shape[0])]
    dist = np.linalg.norm(points - centre, axis=1)
    radius = np.quantile(dist, share)
    profile = np.where(dist < radius, 0.5 * (1.0 + np.cos(np.pi * dist / radius)), 0.0)
    return points + (height_mm * profile)[:, None] * normals


def scan_of(cad_points: np.ndarray, scan_from_cad: Rigid3) -> np.ndarray:
    """The CAD-frame points as a scanner in another frame sees them."""
    return scan_from_cad.apply(cad_points)


def pose_error(cad_from_scan: Rigid3, scan_from_cad: Rigid3) -> tuple[float, float]:
    """(mm, rad) error of an estimated ``cad_from_scan`` against the true ``scan_from_cad``.

    Measured in the CAD frame: the residual motion ``E = cad_from_scan ∘ scan_from_cad`` that the
    estimate applies to the CAD, as translation at the CAD origin (the parts are centred near it) and
    rotation angle. Independent of where the scanner frame happens to be.
    """
    residual = cad_from_scan @ scan_from_cad
    return float(np.linalg.norm(residual.translation_mm)), residual.angle_rad


def predicted_pose_std(
    points: np.ndarray, normals: np.ndarray, sigma_mm: float, efficiency: float = 0.95
) -> tuple[float, float]:
    """RMS translation (mm) and rotation (rad) error of point-to-plane least squares under normal noise.

    Linearising the residual ``n_i · (ω × x_i + t)`` at the true pose gives the covariance
    ``σ² (JᵀJ)⁻¹`` with rows ``J_i = [x_i × n_i, n_i]``; the RMS of the error vectors is the square root
    of the trace of each block. ``efficiency`` is the robust kernel's asymptotic efficiency (Tukey with
    c = 4.685: 95 %), which inflates the variance by its inverse.
    """
    J = np.hstack([np.cross(points, normals), normals])
    cov = sigma_mm**2 * np.linalg.inv(J.T @ J) / efficiency
    return float(np.sqrt(np.trace(cov[3:, 3:]))), float(np.sqrt(np.trace(cov[:3, :3])))


def max_surface_distance(cad: Mesh, points_cad: np.ndarray) -> float:
    """Largest distance (mm) of CAD-frame points to the CAD surface (exact, float64 near edges)."""
    surface = MeshSurface(cad)
    return float(surface.closest_centered(points_cad - surface.origin_mm).distance_mm.max())
