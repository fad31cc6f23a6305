"""Seeded synthetic datasets on disk: images + ``truth.json`` (+ ``truth.npz``), for ``asbuilt synth KIND OUTDIR``.

Kinds (:data:`DATASET_KINDS`):

``photo``
    A plate with holes lying on an A4 ArUco mat on a table, one photo from above with a small tilt
    (the input of photo gauging): ``photo.png``; truth has the mat layout, the markers' world corners,
    the part's dimensions and top profile, the camera.
``views``
    Front, top and side photos (narrow field of view, "orthographic-ish") of an L-bracket carrying a
    red reference circle sticker on each of the three faces: ``front.jpg``, ``top.jpg``, ``side.jpg``,
    taken with one camera whose intrinsics are in ``camera.json`` (for ``asbuilt reverse --calibration``).
``rgbd``
    An orbit of colour + depth frames around an L-bracket on a table: ``color_000.png`` and
    ``depth_000.png`` (uint16, ``depth_scale_mm`` per unit, 0 = invalid), ...
``projector``
    A box and a sphere lit by a projector showing white, black, a checkerboard and vertical stripes:
    ``capture_000.png`` ... and the patterns in ``pattern_000.png`` ...; truth has the projector's
    calibration (``K``, ``dist``, ``size``, ``projector_from_world``, ``projector_from_camera``) and the
    per-pixel projector coordinates in ``truth.npz``.

Every kind takes well under 10 s at its default size on a 2-core machine.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from asbuilt.errors import InputError, InvalidValueError
from asbuilt.frames import Rigid3
from asbuilt.geometry.camera import CameraIntrinsics
from asbuilt.io import atomic_write_text
from asbuilt.synth import markers as mk
from asbuilt.synth import parts
from asbuilt.synth.camera import PinholeCamera
from asbuilt.synth.depth import DepthNoise, render_depth
from asbuilt.synth.paths import fixed_views, orbit
from asbuilt.synth.photo import render_photo
from asbuilt.synth.projector import prepare_capture
from asbuilt.synth.scene import Material, PointLight, Scene, SceneObject, Table
from asbuilt.synth.sensor import SensorNoise
from asbuilt.synth.truth import write_truth

__all__ = ["DATASET_KINDS", "photo_gauging_scene", "write_dataset"]

DATASET_KINDS = ("photo", "views", "rgbd", "projector")
_DEFAULT_SIZE = {"photo": (1280, 960), "views": (1280, 960), "rgbd": (640, 480), "projector": (1280, 960)}
_DEFAULT_FRAMES = {"rgbd": 8}

Progress = Callable[[int, int], None]
_JPEG_QUALITY_FLAG = 1  # cv2.IMWRITE_JPEG_QUALITY (kept here so that importing this module does not load cv2)


def _metal(rng: np.random.Generator) -> Material:
    grey = rng.uniform(0.32, 0.42)
    return Material(np.array([grey, grey * 1.02, grey * 1.06]), specular=0.25, shininess=30.0, texture="noise",
                    texture_scale_mm=2.5, texture_contrast=0.25, texture_seed=int(rng.integers(1 << 30)))


def _table(rng: np.random.Generator) -> Table:
    return Table(Material(np.array([0.45, 0.36, 0.27]), texture="noise", texture_scale_mm=12.0,
                          texture_contrast=0.35, texture_seed=int(rng.integers(1 << 30))),
                 half_size_mm=np.array([600.0, 450.0]))


def _intrinsics(size: tuple[int, int], hfov_deg: float, rng: np.random.Generator, *, strength: float = 1.0
                ) -> CameraIntrinsics:
    w, h = size
    dist = strength * np.array([rng.uniform(-0.08, -0.02), rng.uniform(0.0, 0.03), rng.uniform(-5e-4, 5e-4),
                                rng.uniform(-5e-4, 5e-4), 0.0])
    base = CameraIntrinsics.from_fov(w, h, hfov_deg=hfov_deg)
    K = base.K.copy()
    K[0, 2] += rng.uniform(-0.01, 0.01) * w
    K[1, 2] += rng.uniform(-0.01, 0.01) * h
    return CameraIntrinsics(K, dist, w, h)


def photo_gauging_scene(seed: int = 0, size: tuple[int, int] = (1280, 960)
                        ) -> tuple[Scene, PinholeCamera, dict[str, Any]]:
    """The ``photo`` dataset's scene: ``(scene, camera, mat layout)``, seeded.

    A 120 x 80 x 6 mm plate with four holes (8, 8, 12, 16 mm) near the centre of an A4 landscape mat of
    eight 30 mm DICT_4X4_50 markers, on a textured table; a camera ~420 mm above with a 1–4° tilt.
    """
    rng = np.random.default_rng(seed)
    layout = mk.aruco_mat_layout("A4", landscape=True)
    world_from_mat = mk.world_from_mat_centered(layout, 0.0, 0.0, rng.uniform(-0.05, 0.05))
    plate = parts.plate_with_holes()
    pose = Rigid3.from_rotvec([0.0, 0.0, rng.uniform(-0.3, 0.3)], [rng.uniform(-12, 12), rng.uniform(-8, 8), 0.0])
    scene = Scene((SceneObject.from_part(plate, pose, material=_metal(rng), object_id=1),), table=_table(rng),
                  markers=mk.markers_from_layout(layout, world_from_mat),
                  lights=(PointLight(np.array([rng.uniform(-200, 200), rng.uniform(-250, -100), 900.0]), 0.7),),
                  ambient=0.35)
    w, h = size
    tilt = math.radians(rng.uniform(1.0, 4.0))
    azimuth = rng.uniform(0.0, 2.0 * math.pi)
    height = 420.0
    eye = np.array([height * math.tan(tilt) * math.cos(azimuth), height * math.tan(tilt) * math.sin(azimuth), height])
    camera = PinholeCamera.look_at(_intrinsics((w, h), 52.0, rng), eye, [0.0, 0.0, 0.0], up=[0.0, 1.0, 0.0])
    return scene, camera, layout


def _save(path: Path, image: np.ndarray, params: list[int] | None = None) -> str:
    import cv2

    if not cv2.imwrite(str(path), image, params or []):
        raise InputError(f"could not write {path}", hint="check that the output folder is writable")
    return path.name


def _photo(outdir: Path, seed: int, size: tuple[int, int], frames: int | None, progress: Progress | None
           ) -> dict[str, Any]:
    scene, camera, layout = photo_gauging_scene(seed, size)
    options: dict[str, Any] = {"supersample": 4, "blur_sigma_px": 0.5, "noise": SensorNoise(3000.0, 4.0),
                               "vignetting": 0.3, "gamma": 2.2}
    render = render_photo(scene, camera, rng=np.random.default_rng([seed, 1]), **options)
    image = _save(outdir / "photo.png", render.image)
    frame, arrays = render.truth.to_json("photo_")
    if progress is not None:
        progress(1, 1)
    return {"truth": {"scene": scene.to_dict(), "layout": layout,
                      "frames": [{"name": "photo", "image": image, **frame}],
                      "render": _options_json(options)}, "arrays": arrays}


def _options_json(options: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in options.items():
        if isinstance(value, SensorNoise):
            out[key] = {"full_well_e": value.full_well_e, "read_noise_e": value.read_noise_e}
        elif isinstance(value, DepthNoise):
            out[key] = value.to_dict()
        else:
            out[key] = value
    return out


def _face_pose(origin: tuple[float, float, float], x_axis: tuple[float, float, float],
               normal: tuple[float, float, float]) -> Rigid3:
    x = np.asarray(x_axis, dtype=np.float64)
    z = np.asarray(normal, dtype=np.float64)
    return Rigid3(np.column_stack([x, np.cross(z, x), z]), np.asarray(origin, dtype=np.float64))


def _views(outdir: Path, seed: int, size: tuple[int, int], frames: int | None, progress: Progress | None
           ) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    length, width, height, t = 80.0, 50.0, 60.0, 15.0
    bracket = parts.l_bracket(length, width, height, t)
    sticker = 10.0
    stickers = (
        mk.CircleSticker(sticker, _face_pose((15.0, 0.0, t), (1, 0, 0), (0, 0, 1)), parent_id=1),
        mk.CircleSticker(sticker, _face_pose((15.0, -width / 2, t / 2), (1, 0, 0), (0, -1, 0)), parent_id=1),
        mk.CircleSticker(sticker, _face_pose((length / 2, 0.0, t / 2), (0, 1, 0), (1, 0, 0)), parent_id=1),
    )
    pose = Rigid3.from_rotvec([0.0, 0.0, rng.uniform(-0.02, 0.02)], [rng.uniform(-3, 3), rng.uniform(-3, 3), 0.0])
    scene = Scene((SceneObject.from_part(bracket, pose, material=_metal(rng), object_id=1),),
                  table=Table(Material(np.array([0.8, 0.8, 0.78]), texture="noise", texture_scale_mm=20.0,
                                       texture_contrast=0.1, texture_seed=int(rng.integers(1 << 30))),
                              half_size_mm=np.array([400.0, 400.0])),
                  markers=stickers, ambient=0.4, background_rgb=np.array([0.85, 0.85, 0.85]),
                  lights=(PointLight(np.array([300.0, -500.0, 700.0]), 0.6),))
    options: dict[str, Any] = {"supersample": 4, "blur_sigma_px": 0.7, "noise": SensorNoise(2000.0, 5.0),
                               "vignetting": 0.3, "gamma": 2.2}
    target = np.array([0.0, 0.0, height / 2.0])
    views = fixed_views(target, 650.0, ("front", "top", "side"))
    frames_out, arrays = [], {}
    gen = np.random.default_rng([seed, 1])
    # one camera takes the three photos; its intrinsics are written as `asbuilt calibrate camera` would
    intrinsics = _intrinsics(size, 16.0, rng, strength=0.5)
    camera_file = {"schema": "asbuilt.camera/1", "camera": intrinsics.to_dict(), "info": "the synthetic views' camera"}
    atomic_write_text(outdir / "camera.json", json.dumps(camera_file, indent=2))
    for i, (name, cam_from_world) in enumerate(views.items()):
        camera = PinholeCamera(intrinsics, cam_from_world)
        render = render_photo(scene, camera, rng=gen, **options)
        image = _save(outdir / f"{name}.jpg", render.image, [_JPEG_QUALITY_FLAG, 92])
        frame, a = render.truth.to_json(f"{name}_")
        frames_out.append({"name": name, "image": image, **frame})
        arrays.update(a)
        if progress is not None:
            progress(i + 1, len(views))
    return {"truth": {"scene": scene.to_dict(), "frames": frames_out, "render": _options_json(options),
                      "jpeg_quality": 92}, "arrays": arrays}


def _rgbd(outdir: Path, seed: int, size: tuple[int, int], frames: int | None, progress: Progress | None
          ) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    bracket = parts.l_bracket(120.0, 80.0, 90.0, 12.0)
    pose = Rigid3.from_rotvec([0.0, 0.0, rng.uniform(-math.pi, math.pi)],
                              [rng.uniform(-10, 10), rng.uniform(-10, 10), 0.0])
    scene = Scene((SceneObject.from_part(bracket, pose, material=_metal(rng), object_id=1),), table=_table(rng),
                  lights=(PointLight(np.array([200.0, -300.0, 1200.0]), 0.7),), ambient=0.35)
    n = frames or _DEFAULT_FRAMES["rgbd"]
    noise = DepthNoise(sigma_coeff_per_mm=1.5e-6, depth_scale_mm=0.1)
    options: dict[str, Any] = {"supersample": 3, "blur_sigma_px": 0.5, "noise": SensorNoise(2000.0, 5.0),
                               "gamma": 2.2}
    intrinsics = _intrinsics(size, 62.0, rng, strength=0.3)
    poses = orbit([0.0, 0.0, 30.0], 600.0, 35.0, n, start_azimuth_deg=rng.uniform(-180, 180))
    frames_out, arrays = [], {}
    gen = np.random.default_rng([seed, 1])
    for i, cam_from_world in enumerate(poses):
        camera = PinholeCamera(intrinsics, cam_from_world)
        render = render_depth(scene, camera, noise=noise, photo_options=options, rng=gen)
        if render.color is None:  # pragma: no cover - render_depth(color=True) always renders it
            raise InvalidValueError("render_depth returned no colour image")
        color = _save(outdir / f"color_{i:03d}.png", render.color.image)
        depth = _save(outdir / f"depth_{i:03d}.png", render.depth_raw)
        frame, a = render.truth.to_json(f"frame_{i:03d}_")
        frames_out.append({"name": f"frame_{i:03d}", "image": color, "depth_image": depth, **frame})
        arrays.update(a)
        if progress is not None:
            progress(i + 1, n)
    return {"truth": {"scene": scene.to_dict(), "frames": frames_out, "depth_scale_mm": noise.depth_scale_mm,
                      "depth_noise": noise.to_dict(), "render": _options_json(options)}, "arrays": arrays}


def _patterns(width: int, height: int) -> list[tuple[str, np.ndarray]]:
    yy, xx = np.mgrid[0:height, 0:width]
    block = max(8, width // 20)
    period = max(8, width // 25)
    return [("white", np.full((height, width), 255, np.uint8)),
            ("black", np.zeros((height, width), np.uint8)),
            ("checker", np.where(((xx // block) + (yy // block)) % 2 == 0, 255, 0).astype(np.uint8)),
            ("stripes", np.where((xx // (period // 2)) % 2 == 0, 255, 0).astype(np.uint8))]


def _projector(outdir: Path, seed: int, size: tuple[int, int], frames: int | None, progress: Progress | None
               ) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    box = parts.box(80.0, 60.0, 30.0)
    ball = parts.sphere(50.0, subdivisions=5)
    scene = Scene((SceneObject.from_part(box, Rigid3.from_rotvec([0, 0, rng.uniform(-0.4, 0.4)], [-35.0, 5.0, 0.0]),
                                         material=Material(np.array([0.7, 0.68, 0.64])), object_id=1),
                   SceneObject.from_part(ball, Rigid3(np.eye(3), np.array([45.0, 10.0, 0.0])),
                                         material=Material(np.array([0.6, 0.62, 0.65])), object_id=2)),
                  table=Table(Material(np.array([0.55, 0.55, 0.55]), texture="noise", texture_scale_mm=15.0,
                                       texture_contrast=0.2, texture_seed=int(rng.integers(1 << 30)))))
    target = np.array([0.0, 0.0, 15.0])
    camera = PinholeCamera.look_at(_intrinsics(size, 45.0, rng, strength=0.4), [0.0, -260.0, 420.0], target,
                                   up=[0.0, 1.0, 0.0])
    pw, ph = max(64, size[0] * 5 // 8), max(48, size[1] * 5 // 8)
    projector = PinholeCamera.look_at(_intrinsics((pw, ph), 58.0, rng, strength=0.2), [150.0, -250.0, 430.0],
                                      target, up=[0.0, 1.0, 0.0])
    setup = prepare_capture(scene, camera, projector, supersample=4)
    patterns = _patterns(pw, ph)
    options = {"ambient": 0.05, "gain": 0.9, "blur_sigma_px": 0.5, "noise": SensorNoise(3000.0, 4.0), "gamma": None}
    gen = np.random.default_rng([seed, 1])
    frames_out = []
    for i, (name, pattern) in enumerate(patterns):
        image = setup.render(pattern, ambient=0.05, gain=0.9, blur_sigma_px=0.5, noise=SensorNoise(3000.0, 4.0),
                             rng=gen)
        frames_out.append({"name": name, "image": _save(outdir / f"capture_{i:03d}.png", image),
                           "pattern": _save(outdir / f"pattern_{i:03d}.png", pattern)})
        if progress is not None:
            progress(i + 1, len(patterns))
    frame, arrays = setup.truth.to_json("camera_")
    arrays["camera_projector_xy"] = np.asarray(setup.projector_xy)
    arrays["camera_lit_mask"] = np.asarray(setup.lit_mask)
    arrays["camera_shadow_mask"] = np.asarray(setup.shadow_mask)
    projector_json = {**projector.to_dict("projector_from_world"),
                      "projector_from_camera": (projector.cam_from_world @ camera.cam_from_world.inverse()).to_list()}
    return {"truth": {"scene": scene.to_dict(), "camera": {"name": "camera", **frame},
                      "projector": projector_json, "captures": frames_out, "render": _options_json(options),
                      "projector_maps": {"projector_xy": "camera_projector_xy", "lit_mask": "camera_lit_mask",
                                         "shadow_mask": "camera_shadow_mask"}},
            "arrays": arrays}


_WRITERS = {"photo": _photo, "views": _views, "rgbd": _rgbd, "projector": _projector}


def write_dataset(kind: str, outdir: str | Path, *, seed: int = 0, size: tuple[int, int] | None = None,
                  frames: int | None = None, progress: Progress | None = None) -> dict[str, Any]:
    """Render the dataset ``kind`` into ``outdir``: images, ``truth.json`` and ``truth.npz``.

    Parameters
    ----------
    kind : str
        One of :data:`DATASET_KINDS`.
    outdir : path
        Created if missing; existing files of the same names are replaced.
    seed : int
        The same seed gives the same scene and the same image bytes.
    size : (width, height), optional
        Camera image size (default 1280 x 960; 640 x 480 for ``rgbd``).
    frames : int, optional
        Number of frames of the ``rgbd`` orbit (default 8).
    progress : callable(done, total), optional
        Called after each frame.

    Returns
    -------
    dict
        A JSON-ready summary: kind, seed, size, files written, seconds.
    """
    if kind not in _WRITERS:
        raise InputError(f"unknown dataset kind {kind!r}", hint=f"use one of: {', '.join(DATASET_KINDS)}")
    w, h = size or _DEFAULT_SIZE[kind]
    if int(w) < 16 or int(h) < 16:
        raise InvalidValueError(f"write_dataset: image size must be at least 16 x 16, got {w} x {h}")
    if frames is not None and int(frames) < 1:
        raise InvalidValueError(f"write_dataset: frames must be >= 1, got {frames}")
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    result = _WRITERS[kind](out, int(seed), (int(w), int(h)), frames, progress)
    truth = {"kind": kind, "seed": int(seed), **result["truth"]}
    write_truth(out, truth, result["arrays"])
    files = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    return {"kind": kind, "seed": int(seed), "size": [int(w), int(h)], "files": files,
            "seconds": round(time.perf_counter() - start, 3)}
