"""Ground truth of renders, and its files: ``truth.json`` beside the images, ``truth.npz`` for per-pixel maps.

``truth.json`` (schema ``asbuilt.synth.truth/1``) holds cameras as ``{"K", "dist", "size",
"cam_from_world": 4x4 row-major}``, object poses ``world_from_object`` (4x4), the parts' dimensions,
marker corners, the images' file names, and under ``"arrays"`` the names (with shape and dtype) of
the arrays stored in ``truth.npz`` (``"arrays_file"``). Units: mm, radians, pixels with the origin at
the centre of the top-left pixel.
"""

from __future__ import annotations

import json
import math
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.io.atomic import atomic_path, atomic_write_text
from asbuilt.synth.camera import PinholeCamera, pixel_grid

__all__ = ["TRUTH_SCHEMA", "FrameTruth", "read_truth", "to_jsonable", "write_truth"]

TRUTH_SCHEMA = "asbuilt.synth.truth/1"
TRUTH_JSON = "truth.json"
TRUTH_NPZ = "truth.npz"


def _readonly(a: np.ndarray, name: str, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    out = np.asarray(a)
    if out.shape != shape:
        raise InvalidValueError(f"FrameTruth.{name}: expected shape {shape}, got {out.shape}")
    if out.dtype != np.dtype(dtype):
        out = out.astype(dtype)
    if out.flags.writeable:
        out = out.view()
        out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class FrameTruth:
    """What one rendered frame shows, per pixel centre and as a whole.

    Attributes
    ----------
    camera : PinholeCamera
        The camera that took the frame.
    depth_mm : (H, W) float64
        Depth (camera-frame z) of the surface seen at each pixel centre, NaN where nothing is hit.
    points_world_mm : (H, W, 3) float64
        The surface point seen at each pixel centre (world, mm), NaN where nothing is hit.
    normals_world : (H, W, 3) float64
        Its outward unit normal (world), NaN where nothing is hit.
    object_id : (H, W) int32
        -1 nothing, 0 the table, >= 1 the object seen.
    marker_index : (H, W) int32
        Index into ``scene["markers"]`` of the marker seen, -1 for none.
    lit_by : (H, W) uint16
        Bit ``i`` set when light ``i`` reaches the point (for projector captures: the projector, bit 0).
    object_poses : dict of int to Rigid3
        ``world_from_object`` of every object in this frame.
    scene : dict
        JSON summary of the scene (:meth:`Scene.to_dict`): objects with their dimensions, the markers'
        true corners, lights.
    """

    camera: PinholeCamera
    depth_mm: np.ndarray
    points_world_mm: np.ndarray
    normals_world: np.ndarray
    object_id: np.ndarray
    marker_index: np.ndarray
    lit_by: np.ndarray
    object_poses: dict[int, Rigid3]
    scene: dict[str, Any]

    def __post_init__(self) -> None:
        h, w = self.camera.height, self.camera.width
        object.__setattr__(self, "depth_mm", _readonly(self.depth_mm, "depth_mm", (h, w), np.float64))
        object.__setattr__(self, "points_world_mm", _readonly(self.points_world_mm, "points_world_mm", (h, w, 3),
                                                              np.float64))
        object.__setattr__(self, "normals_world", _readonly(self.normals_world, "normals_world", (h, w, 3),
                                                            np.float64))
        object.__setattr__(self, "object_id", _readonly(self.object_id, "object_id", (h, w), np.int32))
        object.__setattr__(self, "marker_index", _readonly(self.marker_index, "marker_index", (h, w), np.int32))
        object.__setattr__(self, "lit_by", _readonly(self.lit_by, "lit_by", (h, w), np.uint16))

    @property
    def hit_mask(self) -> np.ndarray:
        """(H, W) bool: a surface (table or object) is seen."""
        return self.object_id >= 0

    def mask(self, object_id: int) -> np.ndarray:
        """(H, W) bool: pixels whose centre sees ``object_id`` (0 = the table)."""
        return self.object_id == int(object_id)

    @property
    def masks(self) -> dict[int, np.ndarray]:
        """``{object_id: (H, W) bool}`` for the table and every object in view."""
        return {int(i): self.object_id == i for i in np.unique(self.object_id) if i >= 0}

    @property
    def shadow_mask(self) -> np.ndarray:
        """(H, W) bool: surface points that no light reaches."""
        return self.hit_mask & (self.lit_by == 0)

    def to_json(self, prefix: str = "", *,
                include_points: bool = False) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """``(json_dict, arrays)`` for :func:`write_truth`; array names start with ``prefix``.

        Points are not stored unless ``include_points``: :meth:`from_json` recomputes them from the depth
        (exactly, to ~1e-12 relative). Normals are stored as float32.
        """
        arrays = {f"{prefix}depth_mm": np.asarray(self.depth_mm),
                  f"{prefix}object_id": np.asarray(self.object_id),
                  f"{prefix}marker_index": np.asarray(self.marker_index, dtype=np.int16),
                  f"{prefix}lit_by": np.asarray(self.lit_by),
                  f"{prefix}normals_world": np.asarray(self.normals_world, dtype=np.float32)}
        if include_points:
            arrays[f"{prefix}points_world_mm"] = np.asarray(self.points_world_mm)
        data = {"camera": self.camera.to_dict(),
                "object_poses": {str(k): v.to_list() for k, v in self.object_poses.items()},
                "arrays_prefix": prefix,
                "maps": {name[len(prefix):]: name for name in arrays}}
        return data, arrays

    @classmethod
    def from_json(cls, data: Mapping[str, Any], arrays: Mapping[str, np.ndarray],
                  scene: dict[str, Any] | None = None) -> FrameTruth:
        """Inverse of :meth:`to_json` (``scene`` is the dataset's scene summary, if any)."""
        try:
            camera = PinholeCamera.from_dict(dict(data["camera"]))
            maps = {k: np.asarray(arrays[v]) for k, v in dict(data["maps"]).items()}
            poses = {int(k): Rigid3.from_matrix(np.asarray(v)) for k, v in dict(data["object_poses"]).items()}
            depth = maps["depth_mm"]
        except KeyError as exc:
            raise InputError(f"truth: missing entry {exc}", hint="was the truth written by asbuilt.synth?") from None
        points = maps.get("points_world_mm")
        if points is None:
            points = points_from_depth(camera, depth)
        return cls(camera, depth, points, np.asarray(maps["normals_world"], dtype=np.float64), maps["object_id"],
                   maps["marker_index"], maps["lit_by"], poses, dict(scene or {}))


def points_from_depth(camera: PinholeCamera, depth_mm: np.ndarray) -> np.ndarray:
    """(H, W, 3) world points of a depth map (NaN where the depth is NaN)."""
    h, w = depth_mm.shape
    rays = camera.rays_cam(pixel_grid(w, h))
    points = camera.world_from_cam.apply(rays * depth_mm.reshape(-1, 1))
    return points.reshape(h, w, 3)


def to_jsonable(value: Any) -> Any:
    """Convert numpy values, :class:`Rigid3`, cameras, paths and tuples to plain JSON types."""
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist())
    if isinstance(value, np.generic):
        return to_jsonable(value.item())
    if isinstance(value, Rigid3):
        return value.to_list()
    if isinstance(value, PinholeCamera):
        return value.to_dict()
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_truth(outdir: str | Path, truth: Mapping[str, Any], arrays: Mapping[str, np.ndarray] | None = None,
                *, compress: bool = True) -> Path:
    """Write ``truth.json`` (and ``truth.npz`` when there are arrays) into ``outdir``; returns the JSON's path.

    Parameters
    ----------
    outdir : path
        Created if missing. Files are written atomically (temporary name, then rename).
    truth : mapping
        JSON-ready data (numpy values, Rigid3 and PinholeCamera are converted).
    arrays : mapping of str to ndarray, optional
        Per-pixel maps; their names, shapes and dtypes are listed in ``truth.json`` under ``"arrays"``.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    data = {"schema": TRUTH_SCHEMA, "units": "mm", **to_jsonable(dict(truth))}
    if arrays:
        data["arrays_file"] = TRUTH_NPZ
        data["arrays"] = {k: {"shape": list(np.shape(v)), "dtype": str(np.asarray(v).dtype)}
                          for k, v in sorted(arrays.items())}
        # an ordinary .npz (np.load reads it), deflated at level 1: ~4x faster than np.savez_compressed
        method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
        with atomic_path(out / TRUTH_NPZ) as tmp, \
                zipfile.ZipFile(tmp, "w", compression=method, compresslevel=1 if compress else None) as zf:
            for name, value in arrays.items():
                with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array(fh, np.ascontiguousarray(value), allow_pickle=False)
    atomic_write_text(out / TRUTH_JSON, json.dumps(data, indent=1, allow_nan=False) + "\n")
    return out / TRUTH_JSON


def read_truth(outdir: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """``(truth dict, arrays)`` from a folder written by :func:`write_truth`.

    Raises
    ------
    InputError
        No ``truth.json``, a corrupt file, another schema, or a missing array file.
    """
    folder = Path(outdir)
    path = folder / TRUTH_JSON
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: not found", hint="point at a folder written by asbuilt synth") from None
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None
    if not isinstance(data, dict) or data.get("schema") != TRUTH_SCHEMA:
        schema = data.get("schema") if isinstance(data, dict) else None
        raise InputError(f"{path}: not an {TRUTH_SCHEMA} file (schema {schema!r})")
    arrays: dict[str, np.ndarray] = {}
    if "arrays_file" in data:
        npz = folder / str(data["arrays_file"])
        try:
            with np.load(npz, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise InputError(f"{npz}: unreadable ({exc})") from None
        missing = set(data.get("arrays", {})) - set(arrays)
        if missing:
            raise InputError(f"{npz}: arrays {sorted(missing)} listed in {path.name} are missing")
    return data, arrays
