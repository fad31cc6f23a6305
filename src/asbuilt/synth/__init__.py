"""Ground-truth scene renderers: photos, RGB-D frames and structured-light captures of known parts.

Users validate their own rigs with them; asbuilt's tests and benchmarks measure against them.
Everything is CPU ray casting (Open3D's ``RaycastingScene``, refined in float64) with exact pinhole
and Brown–Conrady geometry: a rendered 3D point lands at its projected pixel to ~1e-9 px, and every
render returns its truth (cameras, poses, per-pixel points, normals, ids, masks, dimensions),
serialisable to JSON/NPZ beside the images (:mod:`asbuilt.synth.truth`).

World frame: the table is the plane z = 0, +z up, millimetres. Pixels: (x, y) = (column, row) with
the origin at the centre of the top-left pixel. Images are BGR ``uint8`` like OpenCV's.

Importing this package loads no heavy engine: Open3D, trimesh and OpenCV load when first used.
"""

from asbuilt.synth.camera import PinholeCamera, pixel_grid
from asbuilt.synth.datasets import DATASET_KINDS, photo_gauging_scene, write_dataset
from asbuilt.synth.depth import DepthNoise, DepthRender, apply_depth_noise, render_depth
from asbuilt.synth.markers import (
    PAPER_SIZES_MM,
    ArucoMarker,
    CharucoBoard,
    Checkerboard,
    CircleSticker,
    Marker,
    PaperSheet,
    aruco_mat_layout,
    markers_from_layout,
    table_pose,
    world_from_mat_centered,
)
from asbuilt.synth.parts import (
    Part,
    box,
    chord_error,
    cylinder,
    extrude_profile,
    l_bracket,
    plate_with_holes,
    profile_primitives,
    rounded_plate,
    segments_for_radius,
    slotted_bar,
    sphere,
)
from asbuilt.synth.paths import conveyor, fixed_views, orbit, turntable
from asbuilt.synth.photo import PhotoRender, render_photo
from asbuilt.synth.projector import ProjectorCapture, ProjectorSetup, prepare_capture, render_projector_capture
from asbuilt.synth.raycast import RayHits, SceneRaycaster
from asbuilt.synth.scene import DirectionalLight, Light, Material, PointLight, Scene, SceneObject, Table
from asbuilt.synth.sensor import SensorNoise
from asbuilt.synth.truth import FrameTruth, read_truth, write_truth

__all__ = [
    "DATASET_KINDS",
    "PAPER_SIZES_MM",
    "ArucoMarker",
    "CharucoBoard",
    "Checkerboard",
    "CircleSticker",
    "DepthNoise",
    "DepthRender",
    "DirectionalLight",
    "FrameTruth",
    "Light",
    "Marker",
    "Material",
    "PaperSheet",
    "Part",
    "PhotoRender",
    "PinholeCamera",
    "PointLight",
    "ProjectorCapture",
    "ProjectorSetup",
    "RayHits",
    "Scene",
    "SceneObject",
    "SceneRaycaster",
    "SensorNoise",
    "Table",
    "apply_depth_noise",
    "aruco_mat_layout",
    "box",
    "chord_error",
    "conveyor",
    "cylinder",
    "extrude_profile",
    "fixed_views",
    "l_bracket",
    "markers_from_layout",
    "orbit",
    "photo_gauging_scene",
    "pixel_grid",
    "plate_with_holes",
    "prepare_capture",
    "profile_primitives",
    "read_truth",
    "render_depth",
    "render_photo",
    "render_projector_capture",
    "rounded_plate",
    "segments_for_radius",
    "slotted_bar",
    "sphere",
    "table_pose",
    "turntable",
    "world_from_mat_centered",
    "write_dataset",
    "write_truth",
]
