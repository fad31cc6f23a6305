"""A CAD part: the exact B-rep kept beside its tessellation, each triangle tagged with its face."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from asbuilt.errors import InvalidValueError
from asbuilt.geometry import Mesh
from asbuilt.geometry._arrays import frozen_array

__all__ = ["CadPart"]


@dataclass(frozen=True, slots=True)
class CadPart:
    """A nominal part read from CAD (STEP, IGES) or built in code.

    The tessellation is for speed (ray casting, sampling, display); the exact shape is kept so that
    distances can be measured to the true surfaces, free of the chord error of the triangles.

    The B-rep is held as OCP (OCCT) objects; :attr:`shape` and :attr:`faces` hand them out as build123d
    objects, made on first use, because ``import build123d`` costs seconds that reading and inspecting a
    part do not need. A build123d ``Shape``/``Face`` given to the constructor is unwrapped.

    Attributes
    ----------
    brep : OCP TopoDS_Shape
        The exact B-rep in millimetres. Opaque here.
    mesh : Mesh
        Tessellation in mm. Vertices are welded along face seams, so a closed solid gives a watertight
        mesh; triangles face outwards.
    face_ids : (F,) int64
        For each triangle of ``mesh``, the index into ``brep_faces`` of the B-rep face it approximates.
    brep_faces : tuple of OCP TopoDS_Face
        The B-rep faces, in the order build123d's ``shape.faces()`` gives them.
    chordal_tolerance_mm : float
        Largest distance allowed between a triangle and its face (OCCT's linear deflection, absolute).
    angular_tolerance_deg : float
        Largest angle allowed between the normals of neighbouring triangles on a curved face.
    source : str
        Where the part came from (a file name, or a description for shapes built in code).
    units : str
        The length unit the source was read in (``"mm"``, ``"in"``, ...); coordinates are mm regardless.
    """

    brep: Any
    mesh: Mesh
    face_ids: np.ndarray
    brep_faces: tuple[Any, ...]
    chordal_tolerance_mm: float
    angular_tolerance_deg: float
    source: str = ""
    units: str = "mm"
    _build123d: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.mesh, Mesh):
            raise InvalidValueError(f"CadPart.mesh: expected a Mesh, got {type(self.mesh).__name__}")
        face_ids = frozen_array(self.face_ids, "face_ids", (self.mesh.faces.shape[0],), dtype=np.int64, owner="CadPart")
        faces = tuple(getattr(f, "wrapped", f) for f in self.brep_faces)
        if face_ids.size and (face_ids.min() < 0 or face_ids.max() >= len(faces)):
            raise InvalidValueError(
                f"CadPart.face_ids: indices must lie in [0, {len(faces) - 1}], got [{face_ids.min()}, {face_ids.max()}]"
            )
        for name in ("chordal_tolerance_mm", "angular_tolerance_deg"):
            value = float(getattr(self, name))
            if not math.isfinite(value) or value <= 0.0:
                raise InvalidValueError(f"CadPart.{name}: must be a positive finite number, got {value}")
            object.__setattr__(self, name, value)
        object.__setattr__(self, "brep", getattr(self.brep, "wrapped", self.brep))
        object.__setattr__(self, "face_ids", face_ids)
        object.__setattr__(self, "brep_faces", faces)

    @property
    def shape(self) -> Any:
        """The exact B-rep as a build123d ``Shape`` (loads build123d on first use)."""
        if "shape" not in self._build123d:
            from build123d import Shape

            self._build123d["shape"] = Shape.cast(self.brep)
        return self._build123d["shape"]

    @property
    def faces(self) -> tuple[Any, ...]:
        """The B-rep faces as build123d ``Face`` objects, in :attr:`brep_faces` order (loads build123d)."""
        if "faces" not in self._build123d:
            from build123d import Face

            self._build123d["faces"] = tuple(Face(f) for f in self.brep_faces)
        return self._build123d["faces"]

    @property
    def n_faces(self) -> int:
        """Number of B-rep faces."""
        return len(self.brep_faces)

    def triangles_of_face(self, index: int) -> np.ndarray:
        """(k,) int64 indices of the mesh triangles that approximate B-rep face ``index``."""
        if not 0 <= index < len(self.brep_faces):
            raise InvalidValueError(
                f"CadPart.triangles_of_face: index {index} outside [0, {len(self.brep_faces) - 1}]")
        return np.flatnonzero(self.face_ids == index)
