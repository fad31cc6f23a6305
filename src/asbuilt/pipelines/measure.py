"""Photo gauging: photos of parts with a reference -> measured profiles -> ``measure`` run folder.

Steps per photo: read -> quality (focus, exposure) -> reference (ArUco mat, circle sticker, board)
-> segmentation (GrabCut seeded from the image, reference masked out) -> sub-pixel outlines and
holes -> table-plane millimetres (each edge point on the face it belongs to) -> primitives and
dimensions with uncertainties. :func:`write_measurement` writes the run folder.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from asbuilt.errors import AsbuiltError, CalibrationError, InputError, InvalidValueError

if TYPE_CHECKING:
    from asbuilt.profile.dimensions import MeasuredObject

__all__ = ["MAX_DEPARTURE_PX", "MeasurementModel", "PhotoMeasurement", "ReferenceSpec", "departure_warning",
           "measure_photos", "parse_reference", "read_calibration", "write_measurement"]

SCHEMA = "asbuilt.measurement/1"


class MeasurementModel(BaseModel):
    """``measurement.json`` (schema ``asbuilt.measurement/1``); coordinates in mm in the mat plane."""

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    schema_: Literal["asbuilt.measurement/1"] = Field("asbuilt.measurement/1", alias="schema")
    scale: dict[str, Any] = Field(description="method, mm_per_px, rectified, uncertainty_mm_per_px, mapping details")
    objects: list[dict[str, Any]] = Field(description="measured parts (never the reference)")
    images: list[dict[str, Any]] = Field(description="per photo: file, size, quality, scale")
    thickness_mm: float | None
    warnings: list[str]
    provenance: dict[str, Any]

    def to_json(self) -> str:
        return self.model_dump_json(by_alias=True, indent=2)


@dataclass(frozen=True, slots=True)
class ReferenceSpec:
    """``kind``: ``"circle"`` (``diameter_mm``, ``color``), ``"aruco"`` (``layout``) or ``"board"`` (``board``)."""

    kind: str
    diameter_mm: float | None = None
    color: str | None = None
    layout: Any = None
    board: Any = None
    source: str = ""


def parse_reference(reference: str | None = None, markers: str | Path | None = None, board: str | None = None,
                    *, color: str | None = None) -> ReferenceSpec:
    """One of ``--reference circle:DIAMETER_MM``, ``--markers LAYOUT.json`` (or a paper size), ``--board SPEC``."""
    given = [x is not None for x in (reference, markers, board)]
    if sum(given) != 1:
        raise InputError("give exactly one reference: --reference circle:DIAMETER_MM, --markers LAYOUT.json or "
                         "--board SPEC")
    if reference is not None:
        kind, _, value = reference.partition(":")
        if kind != "circle":
            raise InputError(f"--reference {reference!r}: expected circle:DIAMETER_MM (e.g. circle:25)")
        try:
            d = float(value)
        except ValueError:
            d = math.nan
        if not (math.isfinite(d) and d > 0):
            raise InputError(f"--reference {reference!r}: the diameter must be a positive number of mm")
        return ReferenceSpec("circle", diameter_mm=d, color=color, source=reference)
    if markers is not None:
        from asbuilt.calibrate.mat import MatLayout, mat_layout
        from asbuilt.synth.markers import PAPER_SIZES_MM

        if str(markers) in PAPER_SIZES_MM:
            return ReferenceSpec("aruco", layout=mat_layout(str(markers)), source=str(markers))
        path = Path(markers)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise InputError(f"--markers {path}: no such file",
                             hint="write one with `asbuilt mat --out mat.pdf` (it writes mat.json)") from None
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise InputError(f"--markers {path.name}: not a readable JSON layout ({exc})") from None
        return ReferenceSpec("aruco", layout=MatLayout.from_dict(data, source=path.name), source=str(path))
    from asbuilt.calibrate.board import BoardSpec

    return ReferenceSpec("board", board=BoardSpec.parse(str(board)), source=str(board))


def read_calibration(path: str | Path | None) -> Any:
    """A :class:`CameraIntrinsics` from ``asbuilt calibrate camera`` output (or ``{"K", "dist", "size"}``)."""
    if path is None:
        return None
    from asbuilt.geometry.camera import CameraIntrinsics

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"--calibration {p}: no such file") from None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"--calibration {p.name}: not a readable JSON calibration ({exc})") from None
    if isinstance(data, dict) and "camera" in data and isinstance(data["camera"], dict):
        data = data["camera"]
    try:
        return CameraIntrinsics.from_dict(data)
    except (InvalidValueError, AttributeError) as exc:
        raise CalibrationError(f"--calibration {p.name}: {exc}",
                               hint="use the camera.json written by `asbuilt calibrate camera`") from None


@dataclass(frozen=True, slots=True)
class PhotoMeasurement:
    """What one photo gave: the image, its reference, parts' masks, measured objects, warnings."""

    path: Path
    image: np.ndarray
    reference: Any
    objects: list[Any]
    rings_px: list[tuple[np.ndarray, list[np.ndarray]]]
    quality: dict[str, float]
    warnings: list[str] = field(default_factory=list)


def _find_reference(image: np.ndarray, spec: ReferenceSpec, intrinsics: Any, thickness_mm: float
                    ) -> tuple[Any, list[str], Any]:
    if spec.kind == "aruco":
        from asbuilt.calibrate.markers import marker_mapping

        ref, notes = marker_mapping(image, spec.layout, intrinsics=intrinsics)
        return ref, notes, None
    if spec.kind == "board":
        from asbuilt.calibrate.board import board_mapping

        ref, notes = board_mapping(image, spec.board, intrinsics=intrinsics)
        return ref, notes, None
    from asbuilt.calibrate.circle import circle_mapping

    assert spec.diameter_mm is not None
    ref, circle, notes = circle_mapping(image, spec.diameter_mm, color=spec.color, intrinsics=intrinsics)
    return ref, notes, circle


def _with_reference_height(ref: Any, height_mm: float) -> Any:
    import dataclasses

    from asbuilt.calibrate.plane import PlaneMapping

    m: PlaneMapping = ref.mapping
    above = m.camera_center_mm[2] - m.reference_height_mm
    mapping = dataclasses.replace(m, reference_height_mm=height_mm,
                                  camera_center_mm=np.array([*m.camera_center_mm[:2], height_mm + above]))
    return dataclasses.replace(ref, mapping=mapping)


def measure_photo(path: str | Path, spec: ReferenceSpec, *, intrinsics: Any = None, thickness_mm: float | None = None,
                  roi: tuple[int, int, int, int] | None = None, tolerance_mm: float | None = None,
                  search_px: float | None = None, image: np.ndarray | None = None) -> PhotoMeasurement:
    """Measure every part in one photo (see the module notes). ``image`` skips reading ``path``."""
    from asbuilt.profile.dimensions import HoleEdge, measure_profile
    from asbuilt.profile.outline import colour_at_full_resolution, linear_channels, subpixel_rings, trace_regions
    from asbuilt.profile.rectify import hole_to_mm, outline_to_mm
    from asbuilt.segment.image import check_image_quality, segment_parts

    p = Path(path)
    if image is None:
        from asbuilt.io import read_image

        image = read_image(p)
    if min(image.shape[:2]) < MIN_PHOTO_PX:
        raise InputError(f"{p.name}: the photo is {image.shape[1]}x{image.shape[0]} px, too small to measure a part "
                         f"in (at least {MIN_PHOTO_PX} px a side)", hint="give the camera's full-size photo")
    warnings: list[str] = []
    quality = check_image_quality(image)
    t = float(thickness_mm or 0.0)
    ref, notes, circle = _find_reference(image, spec, intrinsics, t)
    warnings += notes
    keep_inside = ref.exclude_px if spec.kind == "circle" else ()
    parts = segment_parts(image, exclude_px=ref.exclude_px, region_px=ref.region_px, roi=roi,
                          keep_inside=keep_inside)
    if circle is not None:
        on_part = any(p_.mask[round(circle.center_px[1]), round(circle.center_px[0])] for p_ in parts)
        if on_part and t > 0:
            ref = _with_reference_height(ref, t)
        elif on_part:
            warnings.append("the sticker lies on the part: its faces are measured in the sticker's plane; give "
                            "--thickness to correct the edges seen at the part's foot")
    camera_height = float(ref.mapping.camera_center_mm[2])  # above the table (a sticker on the part: moved up)
    if t >= camera_height:
        raise InputError(f"--thickness {t:g} mm: the camera is {camera_height:.0f} mm above the table, so no part "
                         "under it is that thick", hint="give the part's thickness in mm")
    if thickness_mm is None:
        warnings.append("no --thickness: the outline is taken in the reference plane (a part of thickness t "
                        "reads larger by about t / camera height); no solid is written")
    linear = linear_channels(image)
    full_colour = colour_at_full_resolution(image)
    h, w = image.shape[:2]
    work_px = math.sqrt(h * w / 500_000.0)  # full-resolution pixels per pixel of the segmentation's image
    if search_px is None:
        search_px = max(5.0, 2.5 * work_px + 3.0)
    rel = ref.mapping.uncertainty_mm_per_px / ref.mapping.mm_per_px
    objects: list[MeasuredObject] = []
    rings_px = []
    for part in parts:
        for outer, holes in trace_regions(part.mask):
            o, hs = subpixel_rings(linear, part.mask, outer, holes, search_px=search_px,
                                   smooth_px=max(1.5, work_px), full_colour=full_colour)
            if len(o.points_px) < 16:
                continue
            mm, _, kept = outline_to_mm(linear, o.points_px, o.normals, ref.mapping, t, by_colour=o.by_colour)
            # most points fit neither the top face nor the foot: a wrong thickness (the points left out for
            # being placed by colour alone are not a sign of it)
            fits = (kept | o.by_colour).mean()
            if fits < 0.5:
                warnings.append(f"only {fits:.0%} of a part's outline fits its top face or its foot seen "
                                f"with --thickness {t:g} mm: check the thickness")
            if len(mm) < 16:
                continue
            hole_mm = [HoleEdge(*hole_to_mm(hr.points_px, hr.normals, ref.mapping, t, hr.by_colour)) for hr in hs
                       if len(hr.points_px) >= 12]
            try:
                measured = measure_profile(mm, hole_mm, tolerance_mm=tolerance_mm, scale_rel_uncertainty=rel,
                                           pixel_mm=ref.mapping.mm_per_px,
                                           unsure=None if full_colour else o.by_colour[kept])
            except InvalidValueError as exc:
                warnings.append(f"a region was skipped: {exc} (a speck or a shadow's strip, not a part)")
                continue
            departure = departure_warning(measured, ref.mapping.mm_per_px)
            if departure:
                warnings.append(f"{p.name}, part {len(objects)}: {departure}")
            objects.append(measured)
            rings_px.append((o.points_px, [hr.points_px for hr in hs if len(hr.points_px) >= 12]))
    if not objects:
        from asbuilt.errors import SegmentationError

        raise SegmentationError(f"{p.name}: no part outline could be located", hint="retake the photo sharper")
    return PhotoMeasurement(p, image, ref, objects, rings_px, quality.to_dict(), warnings)


#: the smallest photo side measured (px): a reference and a part need more than a thumbnail
MIN_PHOTO_PX = 100

#: outline departure from its fitted primitives (RMS, px) beyond which a photo's part gets a warning: on the
#: measurement benchmark's 176 photos (four seeds) 17 passed it, among them the three worst (0.65-1.7 % off),
#: 8 of the 48 more than 0.1 % off, and 7 within 0.05 %
MAX_DEPARTURE_PX = 1.5


def departure_warning(measured: MeasuredObject, mm_per_px: float) -> str | None:
    """The warning for a part whose outline departs from its fitted lines and arcs by more than
    ``MAX_DEPARTURE_PX`` (RMS), or None: a shadow or a wall may have been taken for the edge in places."""
    departure_px = float(measured.uncertainty["outline_departure_mm"]) / mm_per_px
    if not departure_px > MAX_DEPARTURE_PX:
        return None
    return (f"its outline departs from the fitted lines and arcs by {departure_px:.1f} px RMS: a shadow or a wall "
            "may have been taken for its edge in places (its uncertainties are widened accordingly); if its "
            "dimensions matter, light it evenly from above, or shade it from low lights, and measure again")


def _object_json(k: int, obj: Any, image_name: str) -> dict[str, Any]:
    from asbuilt.profile.dimensions import primitive_json

    bbox = {key: obj.bbox[key] for key in ("width_mm", "height_mm", "center_mm", "angle_deg")}
    holes = []
    for hole in obj.holes:
        circle = None
        if hole.circle is not None:
            circle = {"center_mm": hole.circle.center_mm.tolist(), "diameter_mm": 2.0 * hole.circle.radius_mm,
                      "roundness_mm": hole.circle.roundness_mm, "center_sigma_mm": hole.circle_sigma_mm[0],
                      "diameter_sigma_mm": hole.circle_sigma_mm[1]}
        holes.append({"outline_mm": np.round(hole.outline_mm, 5).tolist(), "circle": circle,
                      "primitives": [primitive_json(p) for p in hole.primitives]})
    return {"id": k, "image": image_name, "is_reference": False, "area_mm2": obj.area_mm2,
            "perimeter_mm": obj.perimeter_mm, "bbox": bbox, "bbox_corners_mm": obj.bbox["corners_mm"],
            "outline_mm": np.round(obj.outline_mm, 5).tolist(), "holes": holes,
            "primitives": [primitive_json(p) for p in obj.primitives],
            "edges": obj.edges, "hole_distances": obj.hole_distances, "uncertainty": obj.uncertainty,
            "fit": {"tolerance_mm": obj.tolerance_mm, "edge_noise_mm": obj.noise_mm}}


def measure_photos(paths: list[str | Path], spec: ReferenceSpec, *, calibration: str | Path | None = None,
                   thickness_mm: float | None = None, roi: tuple[int, int, int, int] | None = None,
                   tolerance_mm: float | None = None, progress: Any = None) -> tuple[MeasurementModel,
                                                                                      list[PhotoMeasurement]]:
    """Measure every photo; returns the ``measurement.json`` model and the per-photo results."""
    from asbuilt.report.provenance import provenance

    if not paths:
        raise InputError("no photo given")
    if thickness_mm is not None and not (math.isfinite(thickness_mm) and thickness_mm > 0):
        raise InputError(f"--thickness {thickness_mm}: must be a positive number of mm")
    start = time.perf_counter()
    intrinsics = read_calibration(calibration)
    results = []
    for i, path in enumerate(paths):
        try:
            results.append(measure_photo(path, spec, intrinsics=intrinsics, thickness_mm=thickness_mm, roi=roi,
                                         tolerance_mm=tolerance_mm))
        except AsbuiltError as exc:
            if len(paths) == 1 or Path(path).name in exc.message:
                raise
            raise type(exc)(f"{Path(path).name}: {exc.message}", hint=exc.hint) from None  # which of the photos
        if progress is not None:
            progress(i + 1, len(paths))
    objects: list[dict[str, Any]] = []
    images: list[dict[str, Any]] = []
    warnings: list[str] = []
    for r in results:
        images.append({"file": r.path.name, "size": [int(r.image.shape[1]), int(r.image.shape[0])],
                       "quality": r.quality, "scale": r.reference.mapping.to_dict(), "objects": len(r.objects)})
        for obj in r.objects:
            objects.append(_object_json(len(objects), obj, r.path.name))
        warnings += [f"{r.path.name}: {w}" if len(results) > 1 else w for w in r.warnings]
    first = results[0].reference.mapping
    scale = {"method": first.method, "mm_per_px": float(first.mm_per_px), "rectified": bool(first.rectified),
             "uncertainty_mm_per_px": float(first.uncertainty_mm_per_px),
             "reference": spec.source, "undistorted": intrinsics is not None}
    options = {"reference": spec.kind, "reference_source": spec.source, "calibration": None if calibration is None
               else str(calibration), "thickness_mm": thickness_mm, "roi": list(roi) if roi else None,
               "tolerance_mm": tolerance_mm}
    inputs = {f"image_{i}": Path(p) for i, p in enumerate(paths)}
    if calibration is not None:
        inputs["calibration"] = Path(calibration)
    if spec.kind == "aruco" and Path(spec.source).is_file():
        inputs["markers"] = Path(spec.source)
    model = MeasurementModel.model_validate(dict(
        scale=scale, objects=objects, images=images, thickness_mm=thickness_mm, warnings=list(dict.fromkeys(warnings)),
        provenance=provenance(inputs=inputs, options=options, seconds=time.perf_counter() - start)))
    return model, results


def write_measurement(outdir: Path, model: MeasurementModel, results: list[PhotoMeasurement]) -> list[str]:
    """Write measurement.json, profile.dxf, profile.svg, part.step + part.stl (with a thickness),
    part.FCMacro, part.CATScript, overlay.png (one per photo beyond the first) and report.html."""
    from asbuilt.cad.sketch import catia_macro, dxf_bytes, freecad_macro, svg_text
    from asbuilt.io import atomic_write_bytes, atomic_write_text, write_image
    from asbuilt.profile.overlay import draw_overlay

    files = ["measurement.json"]
    atomic_write_text(outdir / "measurement.json", model.to_json())
    loops = [obj.loops() for r in results for obj in r.objects]
    atomic_write_bytes(outdir / "profile.dxf", dxf_bytes(loops))
    atomic_write_text(outdir / "profile.svg", svg_text(loops))
    files += ["profile.dxf", "profile.svg"]
    t = model.thickness_mm
    main_outline, main_holes = loops[0]
    macro_t = t if t is not None else 1.0
    atomic_write_text(outdir / "part.FCMacro", freecad_macro(main_outline, main_holes, thickness_mm=macro_t))
    atomic_write_text(outdir / "part.CATScript", catia_macro(main_outline, main_holes, thickness_mm=macro_t))
    files += ["part.FCMacro", "part.CATScript"]
    if t is not None:
        from asbuilt.cad.solid import extrude_loops, solid_to_mesh
        from asbuilt.geometry import Mesh
        from asbuilt.io import write_mesh, write_step

        solids = [extrude_loops(o, h, thickness_mm=t) for o, h in loops]
        if len(solids) == 1:
            shape = solids[0]
        else:
            from build123d import Compound

            shape = Compound(solids)
        write_step(outdir / "part.step", shape)
        meshes = [solid_to_mesh(s) for s in solids]
        offset, verts, faces = 0, [], []
        for m in meshes:
            verts.append(m.vertices_mm)
            faces.append(m.faces + offset)
            offset += len(m.vertices_mm)
        write_mesh(outdir / "part.stl", Mesh(np.vstack(verts), np.vstack(faces)))
        files += ["part.step", "part.stl"]
    overlays = []
    for i, r in enumerate(results):
        name = "overlay.png" if i == 0 else f"overlay_{i}.png"
        write_image(outdir / name, draw_overlay(r))
        overlays.append(name)
    files += overlays
    atomic_write_text(outdir / "report.html", _report_page(model, overlays, files))
    files.append("report.html")
    return files


def _report_page(model: MeasurementModel, overlays: list[str], files: list[str]) -> str:
    import datetime

    from asbuilt import __version__
    from asbuilt.report.html import render_page

    return render_page("measure.html", m=model.model_dump(by_alias=True), overlays=overlays, files=files,
                       version=__version__, generated=datetime.datetime.now().isoformat(timespec="seconds"))
