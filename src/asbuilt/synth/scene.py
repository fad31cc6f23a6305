"""Scenes to render: parts with materials, a table plane, markers lying on it, lights.

World frame: millimetres, the table is the plane z = 0, +z up. Colours are linear RGB albedos in
[0, 1] (the images come out as BGR ``uint8`` like OpenCV's, see :mod:`asbuilt.synth.photo`).

Procedural textures are functions of the 3D hit point in the *object's own frame* (the table's frame
is the world), deterministic from ``Material.texture_seed``, so a texture sticks to the surface when
the object moves and feature matching has something to hold on to.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt

from asbuilt.errors import InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry._arrays import frozen_array
from asbuilt.geometry.mesh import Mesh

if TYPE_CHECKING:
    from asbuilt.synth.markers import Marker
    from asbuilt.synth.parts import Part

__all__ = [
    "DirectionalLight",
    "Light",
    "Material",
    "PointLight",
    "Scene",
    "SceneObject",
    "Table",
    "TextureKind",
]

TextureKind = Literal["none", "noise", "checker", "speckle"]
_TEXTURES = ("none", "noise", "checker", "speckle")
_MAX_LIGHTS = 16


def _hash_unit(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Deterministic hash of integer lattice points -> float64 in [0, 1) (splitmix64 finaliser)."""
    h = ix.astype(np.int64).view(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    h ^= iy.astype(np.int64).view(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
    h ^= iz.astype(np.int64).view(np.uint64) * np.uint64(0x165667B19E3779F9)
    h ^= np.uint64((seed * 0x27D4EB2F165667C5) & 0xFFFFFFFFFFFFFFFF)
    h ^= h >> np.uint64(30)
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


_LATTICE = 64


@cache
def _lattice(seed: int) -> np.ndarray:
    """A periodic (64, 64, 64) table of random values in [0, 1) for value noise (read-only)."""
    i = np.arange(_LATTICE**3, dtype=np.int64)
    table = _hash_unit(i, np.full_like(i, 3), np.full_like(i, 5), seed).reshape(_LATTICE, _LATTICE, _LATTICE)
    table.setflags(write=False)
    return table


def _value_noise(p: np.ndarray, seed: int) -> np.ndarray:
    """Smooth 3D value noise of unit lattice spacing (period 64 cells), (N, 3) -> (N,) in [0, 1]."""
    table = _lattice(seed).ravel()
    base = np.floor(p)
    f = p - base
    w = f * f * (3.0 - 2.0 * f)
    i = base.astype(np.int64) & (_LATTICE - 1)
    j = (i + 1) & (_LATTICE - 1)
    wx, wy, wz = w[:, 0], w[:, 1], w[:, 2]
    zi, zj = i[:, 2], j[:, 2]
    out = np.zeros(len(p))
    for xi, ax in ((i[:, 0], 1.0 - wx), (j[:, 0], wx)):
        for yi, ay in ((i[:, 1], 1.0 - wy), (j[:, 1], wy)):
            row = (xi * _LATTICE + yi) * _LATTICE
            out += (ax * ay) * ((1.0 - wz) * np.take(table, row + zi) + wz * np.take(table, row + zj))
    return out


@dataclass(frozen=True, slots=True)
class Material:
    """Surface appearance.

    Attributes
    ----------
    rgb : (3,) float64
        Linear diffuse albedo in [0, 1].
    specular : float
        Blinn-Phong specular strength (0 = matte).
    shininess : float
        Blinn-Phong exponent (larger = tighter highlight).
    texture : {"none", "noise", "checker", "speckle"}
        Procedural albedo texture evaluated at the 3D hit point (object frame): fractal value noise,
        a 3D checker, or random dark speckles (discs where spheres cut the surface).
    texture_scale_mm : float
        Feature size: noise lattice / checker cell / speckle cell size in mm.
    texture_contrast : float
        In [0, 1]: the albedo is ``rgb * (1 - contrast * t)`` for the texture value ``t`` in [0, 1].
    texture_seed : int
        Seed of the texture (lattice offset and random values).
    """

    rgb: np.ndarray = field(default_factory=lambda: np.array([0.7, 0.7, 0.7]))
    specular: float = 0.0
    shininess: float = 40.0
    texture: TextureKind = "none"
    texture_scale_mm: float = 5.0
    texture_contrast: float = 0.5
    texture_seed: int = 0

    def __post_init__(self) -> None:
        rgb = frozen_array(self.rgb, "rgb", (3,), owner="Material")
        if rgb.min() < 0.0 or rgb.max() > 1.0:
            raise InvalidValueError(f"Material.rgb: albedo must lie in [0, 1], got {rgb.tolist()}")
        object.__setattr__(self, "rgb", rgb)
        if self.texture not in _TEXTURES:
            raise InvalidValueError(f"Material.texture: expected one of {_TEXTURES}, got {self.texture!r}")
        if not (math.isfinite(self.texture_scale_mm) and self.texture_scale_mm > 0):
            raise InvalidValueError(f"Material.texture_scale_mm: must be > 0, got {self.texture_scale_mm}")
        if not 0.0 <= self.texture_contrast <= 1.0:
            raise InvalidValueError(f"Material.texture_contrast: must lie in [0, 1], got {self.texture_contrast}")
        if self.specular < 0.0 or self.shininess <= 0.0:
            raise InvalidValueError("Material: specular must be >= 0 and shininess > 0")

    def texture_value(self, points_mm: npt.ArrayLike) -> np.ndarray:
        """Texture value ``t`` in [0, 1] at points of the object frame, (N, 3) mm -> (N,) float64."""
        p = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        if self.texture == "none" or p.shape[0] == 0:
            return np.zeros(p.shape[0])
        offset = _hash_unit(np.arange(3), np.full(3, 7), np.full(3, 11), self.texture_seed) * 997.0
        q = p / self.texture_scale_mm + offset
        if self.texture == "checker":
            cells = np.floor(q).astype(np.int64)
            return (cells.sum(axis=1) % 2).astype(np.float64)
        if self.texture == "noise":
            total = np.zeros(p.shape[0])
            amplitude, norm = 1.0, 0.0
            for octave in range(4):
                total += amplitude * _value_noise(q * (2.0**octave) + 17.0 * octave, self.texture_seed)
                norm += amplitude
                amplitude *= 0.5
            return np.clip((total / norm - 0.5) * 2.2 + 0.5, 0.0, 1.0)
        # speckle: in each cell (present with probability 0.7) a sphere fully inside the cell
        cell = np.floor(q).astype(np.int64)
        ix, iy, iz = cell[:, 0], cell[:, 1], cell[:, 2]
        present = _hash_unit(ix, iy, iz, self.texture_seed + 101) < 0.7
        radius = 0.18 + 0.17 * _hash_unit(ix, iy, iz, self.texture_seed + 102)
        center = np.column_stack([_hash_unit(ix, iy, iz, self.texture_seed + 103 + k) for k in range(3)])
        center = radius[:, None] + center * (1.0 - 2.0 * radius[:, None])
        inside = np.linalg.norm(q - cell - center, axis=1) < radius
        return (present & inside).astype(np.float64)

    def albedo(self, points_mm: npt.ArrayLike) -> np.ndarray:
        """Linear RGB albedo at points of the object frame, (N, 3) mm -> (N, 3) float64 in [0, 1]."""
        t = self.texture_value(points_mm)
        return self.rgb[None, :] * (1.0 - self.texture_contrast * t)[:, None]

    def to_dict(self) -> dict[str, Any]:
        """JSON form."""
        return {"rgb": self.rgb.tolist(), "specular": self.specular, "shininess": self.shininess,
                "texture": self.texture, "texture_scale_mm": self.texture_scale_mm,
                "texture_contrast": self.texture_contrast, "texture_seed": self.texture_seed}


@dataclass(frozen=True, slots=True)
class SceneObject:
    """A mesh placed in the world.

    Attributes
    ----------
    mesh : Mesh
        In the object's own frame (mm).
    world_from_object : Rigid3
        Pose of the object.
    material : Material
    object_id : int
        >= 1; 0 is the table and -1 "nothing" in rendered id maps.
    name : str
    dimensions : dict
        The part's true metric dimensions (JSON-ready), copied into the render truth.
    """

    mesh: Mesh
    world_from_object: Rigid3 = field(default_factory=Rigid3.identity)
    material: Material = field(default_factory=Material)
    object_id: int = 1
    name: str = "part"
    dimensions: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if int(self.object_id) < 1:
            raise InvalidValueError(f"SceneObject.object_id: must be >= 1 (0 is the table), got {self.object_id}")
        if self.mesh.faces.shape[0] == 0:
            raise InvalidValueError(f"SceneObject {self.name!r}: the mesh has no triangles")

    @classmethod
    def from_part(cls, part: Part, world_from_object: Rigid3 | None = None, *, material: Material | None = None,
                  object_id: int = 1, name: str | None = None) -> SceneObject:
        """Place a :class:`~asbuilt.synth.parts.Part` (its dimensions go into the truth)."""
        return cls(part.mesh, world_from_object or Rigid3.identity(), material or Material(), object_id,
                   name or part.name, dict(part.dimensions))

    def moved(self, world_from_object: Rigid3) -> SceneObject:
        """The same object at another pose."""
        return dataclasses.replace(self, world_from_object=world_from_object)


@dataclass(frozen=True, slots=True)
class Table:
    """The support plane z = 0 (world), seen from above.

    Attributes
    ----------
    material : Material
        Its texture is evaluated at world coordinates.
    half_size_mm : (2,) float64 or None
        The table covers ``|x| <= hx, |y| <= hy``; None for an infinite plane.
    """

    material: Material = field(default_factory=lambda: Material(np.array([0.55, 0.5, 0.45]), texture="noise",
                                                                texture_scale_mm=8.0, texture_contrast=0.3))
    half_size_mm: np.ndarray | None = None

    def __post_init__(self) -> None:
        if self.half_size_mm is not None:
            half = frozen_array(self.half_size_mm, "half_size_mm", (2,), owner="Table")
            if half.min() <= 0:
                raise InvalidValueError(f"Table.half_size_mm: must be > 0, got {half.tolist()}")
            object.__setattr__(self, "half_size_mm", half)


@dataclass(frozen=True, slots=True)
class PointLight:
    """A point light at ``position_mm`` (3,) world.

    ``intensity`` is the irradiance factor on a surface facing the light; when
    ``reference_distance_mm`` is set it falls off as ``(reference_distance_mm / distance)**2``.
    """

    position_mm: np.ndarray
    intensity: float = 1.0
    reference_distance_mm: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_mm", frozen_array(self.position_mm, "position_mm", (3,),
                                                             owner="PointLight"))
        if not (math.isfinite(self.intensity) and self.intensity >= 0):
            raise InvalidValueError(f"PointLight.intensity: must be >= 0, got {self.intensity}")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "point", "position_mm": self.position_mm.tolist(), "intensity": self.intensity,
                "reference_distance_mm": self.reference_distance_mm}


@dataclass(frozen=True, slots=True)
class DirectionalLight:
    """A light at infinity; ``towards_light`` (3,) is the direction from the scene to the light (normalised)."""

    towards_light: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    intensity: float = 1.0

    def __post_init__(self) -> None:
        d = frozen_array(self.towards_light, "towards_light", (3,), owner="DirectionalLight")
        norm = float(np.linalg.norm(d))
        if norm == 0.0:
            raise InvalidValueError("DirectionalLight.towards_light: must not be zero")
        unit = d / norm
        unit.setflags(write=False)
        object.__setattr__(self, "towards_light", unit)
        if not (math.isfinite(self.intensity) and self.intensity >= 0):
            raise InvalidValueError(f"DirectionalLight.intensity: must be >= 0, got {self.intensity}")

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "directional", "towards_light": self.towards_light.tolist(), "intensity": self.intensity}


Light = PointLight | DirectionalLight


def _default_lights() -> tuple[Light, ...]:
    return (PointLight(np.array([150.0, -200.0, 900.0]), 0.75),)


@dataclass(frozen=True, slots=True)
class Scene:
    """Everything the renderers see.

    Attributes
    ----------
    objects : tuple of SceneObject
        Parts, each with a distinct ``object_id`` >= 1.
    table : Table or None
        The plane z = 0 (object id 0); None for parts floating in the void.
    markers : tuple of Marker
        Flat printed things (stickers, ArUco markers, boards, paper sheets) on the table or on an
        object's face (:mod:`asbuilt.synth.markers`); later ones lie on top of earlier ones.
    lights : tuple of PointLight or DirectionalLight
        At most 16; each casts shadows.
    ambient : float
        Ambient light level (irradiance factor reaching every surface).
    background_rgb : (3,) float64
        Linear radiance of rays that hit nothing (a backdrop; black by default).
    """

    objects: tuple[SceneObject, ...] = ()
    table: Table | None = field(default_factory=Table)
    markers: tuple[Marker, ...] = ()
    lights: tuple[Light, ...] = field(default_factory=_default_lights)
    ambient: float = 0.3
    background_rgb: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "objects", tuple(self.objects))
        object.__setattr__(self, "markers", tuple(self.markers))
        object.__setattr__(self, "lights", tuple(self.lights))
        ids = [o.object_id for o in self.objects]
        if len(set(ids)) != len(ids):
            raise InvalidValueError(f"Scene.objects: object ids must be distinct, got {ids}")
        if len(self.lights) > _MAX_LIGHTS:
            raise InvalidValueError(f"Scene.lights: at most {_MAX_LIGHTS} lights, got {len(self.lights)}")
        parents = {0, *ids}
        for i, m in enumerate(self.markers):
            if m.parent_id not in parents:
                raise InvalidValueError(f"Scene.markers[{i}]: parent_id {m.parent_id} is not an object of the scene")
            if m.parent_id == 0 and self.table is None:
                raise InvalidValueError(f"Scene.markers[{i}]: lies on the table but the scene has no table")
        if not (math.isfinite(self.ambient) and self.ambient >= 0):
            raise InvalidValueError(f"Scene.ambient: must be >= 0, got {self.ambient}")
        object.__setattr__(self, "background_rgb", frozen_array(self.background_rgb, "background_rgb", (3,),
                                                                owner="Scene"))

    def object(self, object_id: int) -> SceneObject:
        """The object with ``object_id``."""
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise InvalidValueError(f"Scene: no object with id {object_id}")

    def world_from_parent(self, parent_id: int) -> Rigid3:
        """Pose of the table (identity, id 0) or of an object."""
        return Rigid3.identity() if parent_id == 0 else self.object(parent_id).world_from_object

    def with_poses(self, world_from_object: Mapping[int, Rigid3]) -> Scene:
        """A copy with some objects moved: ``{object_id: world_from_object}``."""
        objects = tuple(o.moved(world_from_object[o.object_id]) if o.object_id in world_from_object else o
                        for o in self.objects)
        return dataclasses.replace(self, objects=objects)

    def object_poses(self) -> dict[int, Rigid3]:
        """``{object_id: world_from_object}``."""
        return {o.object_id: o.world_from_object for o in self.objects}

    def markers_truth(self) -> list[dict[str, Any]]:
        """True world positions of every marker (corners, centres), JSON-ready."""
        return [m.truth(self.world_from_parent(m.parent_id)) for m in self.markers]

    def to_dict(self) -> dict[str, Any]:
        """JSON summary: objects (pose, dimensions, material), table, markers' truth, lights."""
        table: dict[str, Any] | None = None
        if self.table is not None:
            table = {"plane": "z = 0", "material": self.table.material.to_dict(),
                     "half_size_mm": None if self.table.half_size_mm is None else self.table.half_size_mm.tolist()}
        return {
            "objects": [{"object_id": o.object_id, "name": o.name, "world_from_object": o.world_from_object.to_list(),
                         "dimensions": o.dimensions, "material": o.material.to_dict(),
                         "triangles": int(o.mesh.faces.shape[0])} for o in self.objects],
            "table": table,
            "markers": self.markers_truth(),
            "lights": [light.to_dict() for light in self.lights],
            "ambient": self.ambient,
            "background_rgb": self.background_rgb.tolist(),
        }

