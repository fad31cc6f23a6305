"""Rigid transforms between named frames.

Transforms are named ``b_from_a``: ``cad_from_scan.apply(points_scan)`` gives points in the CAD frame.
Composition reads right to left: ``c_from_a = c_from_b @ b_from_a``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry._arrays import frozen_array

__all__ = ["Rigid3"]

_ORTHONORMAL_ATOL = 1e-6


@dataclass(frozen=True, slots=True)
class Rigid3:
    """A proper rigid motion ``x_b = R @ x_a + t``.

    Attributes
    ----------
    rotation : (3, 3) float64
        Orthonormal rotation matrix with determinant +1.
    translation_mm : (3,) float64
        Translation in millimetres.
    """

    rotation: np.ndarray
    translation_mm: np.ndarray

    def __post_init__(self) -> None:
        rotation = frozen_array(self.rotation, "rotation", (3, 3), owner="Rigid3")
        translation = frozen_array(self.translation_mm, "translation_mm", (3,), owner="Rigid3")
        error = np.abs(rotation.T @ rotation - np.eye(3)).max()
        if error > _ORTHONORMAL_ATOL or np.linalg.det(rotation) < 0.0:
            raise InvalidValueError(
                f"Rigid3.rotation: not a proper rotation (|R^T R - I| = {error:.2e}, det = "
                f"{np.linalg.det(rotation):.6f}); mirrored or scaled matrices are not rigid motions"
            )
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "translation_mm", translation)

    @classmethod
    def identity(cls) -> Rigid3:
        """The transform that changes nothing."""
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, matrix: npt.ArrayLike) -> Rigid3:
        """Build from a (4, 4) homogeneous matrix whose last row is ``[0, 0, 0, 1]``."""
        m = frozen_array(matrix, "matrix", (4, 4), owner="Rigid3")
        if np.abs(m[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > 1e-9:
            raise InvalidValueError(f"Rigid3.matrix: last row must be [0, 0, 0, 1], got {m[3].tolist()}")
        return cls(m[:3, :3], m[:3, 3])

    @classmethod
    def from_rotvec(cls, rotvec_rad: npt.ArrayLike, translation_mm: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Rigid3:
        """Build from an axis-angle vector (radians) and a translation (mm)."""
        from scipy.spatial.transform import Rotation

        rotvec = frozen_array(rotvec_rad, "rotvec_rad", (3,), owner="Rigid3")
        return cls(Rotation.from_rotvec(np.array(rotvec)).as_matrix(), np.asarray(translation_mm, dtype=np.float64))

    @classmethod
    def look_at(cls, eye_mm: npt.ArrayLike, target_mm: npt.ArrayLike, up: npt.ArrayLike = (0.0, 0.0, 1.0)) -> Rigid3:
        """``cam_from_world`` of a camera at ``eye_mm`` looking at ``target_mm`` (OpenCV axes).

        The camera's +z looks at the target, +x points right and +y down in the image; ``up`` is the
        world direction that appears upwards (it must not be parallel to the viewing direction).
        """
        eye = frozen_array(eye_mm, "eye_mm", (3,), owner="Rigid3")
        target = frozen_array(target_mm, "target_mm", (3,), owner="Rigid3")
        up_vec = frozen_array(up, "up", (3,), owner="Rigid3")
        z = target - eye
        if np.linalg.norm(z) == 0.0:
            raise InvalidValueError("Rigid3.look_at: eye and target coincide")
        z = z / np.linalg.norm(z)
        down = -(up_vec - np.dot(up_vec, z) * z)
        if np.linalg.norm(down) < 1e-12:
            raise InvalidValueError("Rigid3.look_at: 'up' is parallel to the viewing direction; pick another up")
        y = down / np.linalg.norm(down)
        x = np.cross(y, z)
        world_from_cam = np.column_stack([x, y, z])
        rotation = world_from_cam.T
        return cls(rotation, -rotation @ eye)

    @classmethod
    def random(cls, rng: np.random.Generator | int | None = None, *, max_translation_mm: float = 100.0) -> Rigid3:
        """A uniformly random rotation and a translation uniform in a cube of half-size ``max_translation_mm``."""
        from scipy.spatial.transform import Rotation

        gen = np.random.default_rng(rng)
        rotation = Rotation.random(random_state=gen).as_matrix()
        return cls(rotation, gen.uniform(-max_translation_mm, max_translation_mm, 3))

    def as_matrix(self) -> np.ndarray:
        """(4, 4) float64 homogeneous matrix."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.translation_mm
        return m

    def inverse(self) -> Rigid3:
        """``a_from_b`` for this ``b_from_a``."""
        rt = self.rotation.T
        return Rigid3(rt, -rt @ self.translation_mm)

    def compose(self, other: Rigid3) -> Rigid3:
        """``self @ other``: apply ``other`` first, then ``self`` (``c_from_a = c_from_b @ b_from_a``)."""
        return Rigid3(self.rotation @ other.rotation, self.rotation @ other.translation_mm + self.translation_mm)

    def __matmul__(self, other: Rigid3) -> Rigid3:
        if not isinstance(other, Rigid3):
            return NotImplemented
        return self.compose(other)

    def apply(self, points_mm: npt.ArrayLike) -> np.ndarray:
        """Move points: ``(N, 3)`` or ``(3,)`` float64 in frame a -> same shape in frame b (mm)."""
        p = np.asarray(points_mm, dtype=np.float64)
        if p.shape[-1:] != (3,) or p.ndim not in (1, 2):
            raise InvalidValueError(f"Rigid3.apply: expected shape (N, 3) or (3,), got {p.shape}")
        return p @ self.rotation.T + self.translation_mm

    def apply_vectors(self, vectors: npt.ArrayLike) -> np.ndarray:
        """Rotate direction vectors (normals): ``(N, 3)`` -> ``(N, 3)``, no translation."""
        v = np.asarray(vectors, dtype=np.float64)
        if v.shape[-1:] != (3,) or v.ndim not in (1, 2):
            raise InvalidValueError(f"Rigid3.apply_vectors: expected shape (N, 3) or (3,), got {v.shape}")
        return v @ self.rotation.T

    @property
    def angle_rad(self) -> float:
        """Rotation angle in radians, in [0, pi]."""
        cos = (np.trace(self.rotation) - 1.0) / 2.0
        return float(np.arccos(np.clip(cos, -1.0, 1.0)))

    def to_list(self) -> list[list[float]]:
        """4x4 row-major nested list, the JSON form used in every asbuilt output."""
        return self.as_matrix().tolist()
