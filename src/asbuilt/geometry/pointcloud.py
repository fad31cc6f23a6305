"""Point clouds in millimetres with optional normals, colours and named per-point scalar fields."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.geometry._arrays import finite_rows, frozen_array, frozen_optional

if TYPE_CHECKING:
    from asbuilt.frames import Rigid3

__all__ = ["PointCloud"]

_RESERVED = frozenset({"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue"})


@dataclass(frozen=True, slots=True)
class PointCloud:
    """An ordered set of 3D points.

    Attributes
    ----------
    points_mm : (N, 3) float64
        Coordinates in mm. A row of NaN marks a point with no measurement (kept so that the order and
        count of the input survive); infinity is rejected.
    normals : (N, 3) float64 or None
        Unit normals (not checked for length; NaN allowed where the point is NaN).
    colors : (N, 3) uint8 or None
        RGB colours.
    fields : mapping of str to (N,) float64
        Named per-point scalars (``intensity``, ``deviation``, ...). NaN allowed.
    """

    points_mm: np.ndarray
    normals: np.ndarray | None = None
    colors: np.ndarray | None = None
    fields: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        points = frozen_array(self.points_mm, "points_mm", (None, 3), allow_nan=True, owner="PointCloud")
        n = points.shape[0]
        normals = frozen_optional(self.normals, "normals", (n, 3), allow_nan=True, owner="PointCloud")
        colors = None
        if self.colors is not None:
            raw = np.asarray(self.colors)
            if np.issubdtype(raw.dtype, np.floating):
                if raw.size and (np.nanmin(raw) < 0.0 or np.nanmax(raw) > 1.0):
                    raise InvalidValueError("PointCloud.colors: float colours must lie in [0, 1]")
                raw = np.round(np.nan_to_num(raw) * 255.0)
            colors = frozen_array(raw, "colors", (n, 3), dtype=np.uint8, owner="PointCloud")
        fields: dict[str, np.ndarray] = {}
        for name, values in dict(self.fields).items():
            if not isinstance(name, str) or not name.isidentifier() or name in _RESERVED:
                raise InvalidValueError(
                    f"PointCloud.fields: field name {name!r} must be an identifier other than {sorted(_RESERVED)}"
                )
            fields[name] = frozen_array(values, f"fields[{name!r}]", (n,), allow_nan=True, owner="PointCloud")
        object.__setattr__(self, "points_mm", points)
        object.__setattr__(self, "normals", normals)
        object.__setattr__(self, "colors", colors)
        object.__setattr__(self, "fields", MappingProxyType(fields))

    def __len__(self) -> int:
        return int(self.points_mm.shape[0])

    @property
    def valid_mask(self) -> np.ndarray:
        """(N,) bool: True where the point has finite coordinates."""
        return finite_rows(self.points_mm)

    def bounds_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """(min (3,), max (3,)) of the finite points; raises when there are none."""
        valid = self.valid_mask
        if not valid.any():
            raise InvalidValueError("PointCloud: no finite points")
        points = self.points_mm if valid.all() else self.points_mm[valid]
        # column by column: numpy's axis-0 reductions over (N, 3) rows are ~8x slower
        return (np.array([points[:, k].min() for k in range(3)]), np.array([points[:, k].max() for k in range(3)]))

    def select(self, mask_or_index: npt.ArrayLike) -> PointCloud:
        """A new cloud with the chosen points (boolean mask or integer index), all attributes kept."""
        idx = np.asarray(mask_or_index)
        return PointCloud(
            self.points_mm[idx],
            None if self.normals is None else self.normals[idx],
            None if self.colors is None else self.colors[idx],
            {k: v[idx] for k, v in self.fields.items()},
        )

    def with_field(self, name: str, values: npt.ArrayLike) -> PointCloud:
        """A copy with one scalar field added or replaced."""
        fields = dict(self.fields)
        fields[name] = np.asarray(values, dtype=np.float64)
        return PointCloud(self.points_mm, self.normals, self.colors, fields)

    def transformed(self, b_from_a: Rigid3) -> PointCloud:
        """The cloud moved by a rigid transform (normals rotated)."""
        normals = None if self.normals is None else b_from_a.apply_vectors(self.normals)
        return PointCloud(b_from_a.apply(self.points_mm), normals, self.colors, self.fields)

    def to_open3d(self) -> Any:
        """A legacy ``open3d.geometry.PointCloud`` of the finite points (float64; colours in [0, 1])."""
        import open3d as o3d

        valid = self.valid_mask
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(self.points_mm[valid])))
        if self.normals is not None:
            pcd.normals = o3d.utility.Vector3dVector(np.nan_to_num(self.normals[valid]))
        if self.colors is not None:
            pcd.colors = o3d.utility.Vector3dVector(self.colors[valid] / 255.0)
        return pcd

    @classmethod
    def from_open3d(cls, pcd: Any) -> PointCloud:
        """From a legacy ``open3d.geometry.PointCloud`` whose coordinates are in mm."""
        points = np.asarray(pcd.points, dtype=np.float64)
        normals = np.asarray(pcd.normals, dtype=np.float64) if pcd.has_normals() else None
        colors = np.asarray(pcd.colors, dtype=np.float64) if pcd.has_colors() else None
        return cls(points, normals, colors)
