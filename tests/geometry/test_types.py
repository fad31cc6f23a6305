"""PointCloud, Mesh and Profile2D: validation, immutability, interop with trimesh, Open3D and shapely."""

from __future__ import annotations

import numpy as np
import pytest

from asbuilt import Arc2D, Circle2D, InvalidValueError, Line2D, Mesh, PointCloud, Profile2D, Rigid3
from asbuilt.testing import assert_points_close


def _tetra() -> Mesh:
    v = [[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 10.0]]
    f = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    return Mesh(v, f)


class TestPointCloud:
    def test_fields_are_read_only_and_immutable(self, rng: np.random.Generator) -> None:
        cloud = PointCloud(rng.normal(size=(5, 3)), fields={"intensity": np.arange(5.0)})
        with pytest.raises(ValueError, match="read-only"):
            cloud.points_mm[0, 0] = 1.0
        with pytest.raises(ValueError, match="read-only"):
            cloud.fields["intensity"][0] = 3.0
        with pytest.raises(TypeError):
            cloud.fields["other"] = np.zeros(5)  # type: ignore[index]

    def test_nan_rows_kept_inf_rejected(self) -> None:
        cloud = PointCloud([[0.0, 0.0, 0.0], [np.nan, np.nan, np.nan]])
        assert len(cloud) == 2
        np.testing.assert_array_equal(cloud.valid_mask, [True, False])
        with pytest.raises(InvalidValueError, match=r"points_mm: 1 infinite"):
            PointCloud([[0.0, np.inf, 0.0]])

    @pytest.mark.parametrize(
        ("kwargs", "message"),
        [
            ({"points_mm": np.zeros((4, 2))}, r"PointCloud\.points_mm: expected shape \(N, 3\), got \(4, 2\)"),
            ({"normals": np.zeros((3, 3))}, r"PointCloud\.normals: expected shape \(4, 3\), got \(3, 3\)"),
            ({"colors": np.zeros((4, 4))}, r"PointCloud\.colors: expected shape \(4, 3\), got \(4, 4\)"),
            ({"fields": {"deviation": np.zeros(3)}}, r"fields\['deviation'\]: expected shape \(4,\), got \(3,\)"),
            ({"fields": {"x": np.zeros(4)}}, "must be an identifier other than"),
            ({"colors": np.full((4, 3), 2.0)}, r"float colours must lie in \[0, 1\]"),
        ],
    )
    def test_validation_messages(self, kwargs: dict[str, object], message: str) -> None:
        base: dict[str, object] = {"points_mm": np.zeros((4, 3))}
        base.update(kwargs)
        with pytest.raises(InvalidValueError, match=message):
            PointCloud(**base)  # type: ignore[arg-type]

    def test_transform_select_and_open3d(self, rng: np.random.Generator) -> None:
        points = rng.normal(size=(20, 3)) * 50
        normals = rng.normal(size=(20, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        cloud = PointCloud(points, normals, rng.integers(0, 255, (20, 3)), {"q": np.arange(20.0)})
        pose = Rigid3.random(rng)
        moved = cloud.transformed(pose)
        assert_points_close(moved.points_mm, pose.apply(points), atol_mm=1e-9)
        np.testing.assert_allclose(moved.normals, pose.apply_vectors(normals), atol=1e-12)
        part = moved.select(moved.fields["q"] < 5)
        assert len(part) == 5 and part.colors is not None
        back = PointCloud.from_open3d(cloud.to_open3d())
        assert_points_close(back.points_mm, points, atol_mm=1e-12)
        np.testing.assert_array_equal(back.colors, cloud.colors)

    def test_bounds_of_empty_cloud_is_clear(self) -> None:
        with pytest.raises(InvalidValueError, match="no finite points"):
            PointCloud(np.full((3, 3), np.nan)).bounds_mm()


class TestMesh:
    def test_area_normals_and_interop(self) -> None:
        mesh = _tetra()
        assert mesh.area_mm2() == pytest.approx(150.0 + 0.5 * np.sqrt(3) * 100.0)
        tm = mesh.to_trimesh()
        assert tm.is_watertight and tm.volume == pytest.approx(1000.0 / 6.0)
        again = Mesh.from_trimesh(tm)
        np.testing.assert_array_equal(again.faces, mesh.faces)
        o3 = Mesh.from_open3d(mesh.to_open3d())
        np.testing.assert_array_equal(o3.vertices_mm, mesh.vertices_mm)
        # outward normals: the face on z=0 points down
        assert mesh.face_normals()[0] == pytest.approx([0.0, 0.0, -1.0])

    def test_face_index_out_of_range(self) -> None:
        with pytest.raises(InvalidValueError, match=r"Mesh\.faces: indices must lie in \[0, 2\], got \[0, 3\]"):
            Mesh(np.zeros((3, 3)), [[0, 1, 3]])

    def test_nan_vertices_rejected(self) -> None:
        with pytest.raises(InvalidValueError, match=r"Mesh\.vertices_mm: 1 non-finite"):
            Mesh([[0.0, 0.0, np.nan], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])


class TestProfile:
    def test_orientation_normalised_and_area(self) -> None:
        square_cw = [[0, 0], [0, 10], [10, 10], [10, 0]]
        hole_ccw = [[2, 2], [4, 2], [4, 4], [2, 4], [2, 2]]
        profile = Profile2D(square_cw, (hole_ccw,))
        assert profile.area_mm2 == pytest.approx(96.0)
        assert profile.perimeter_mm == pytest.approx(40.0)
        assert len(profile.holes_mm[0]) == 4  # closing point dropped
        polygon = profile.to_shapely()
        assert polygon.area == pytest.approx(96.0) and polygon.exterior.is_ccw
        again = Profile2D.from_shapely(polygon)
        assert again.area_mm2 == pytest.approx(96.0)

    def test_degenerate_rings(self) -> None:
        with pytest.raises(InvalidValueError, match="at least 3 distinct points"):
            Profile2D([[0, 0], [1, 1]])
        with pytest.raises(InvalidValueError, match="zero area"):
            Profile2D([[0, 0], [1, 1], [2, 2]])

    def test_multipolygon_rejected(self) -> None:
        from shapely.geometry import MultiPolygon, box

        with pytest.raises(InvalidValueError, match="split multi-part"):
            Profile2D.from_shapely(MultiPolygon([box(0, 0, 1, 1), box(2, 2, 3, 3)]))

    def test_primitives(self) -> None:
        assert Line2D([0, 0], [3, 4]).length_mm == 5.0
        assert Circle2D([0, 0], 2.5).diameter_mm == 5.0
        arc = Arc2D([0.0, 0.0], 10.0, 0.0, np.pi / 2)
        np.testing.assert_allclose(arc.end_mm, [0.0, 10.0], atol=1e-12)
        assert arc.length_mm == pytest.approx(5 * np.pi)
        with pytest.raises(InvalidValueError, match="radius_mm"):
            Circle2D([0, 0], -1.0)


@pytest.mark.parametrize("high", [1, 50, 10**9, 2**61])
def test_unique_with_inverse_is_numpys_unique(rng, high):
    from asbuilt.geometry._arrays import unique_with_inverse

    keys = rng.integers(0, high, size=5000)  # the largest keys take numpy's own path
    expected = np.unique(keys, return_inverse=True, return_counts=True)
    for got, want in zip(unique_with_inverse(keys), expected, strict=True):
        np.testing.assert_array_equal(got, want)
    for got in unique_with_inverse(np.zeros(0, dtype=np.int64)):
        assert got.shape == (0,)


def test_finite_rows_and_bounds_skip_rows_with_any_nan(rng):
    from asbuilt.geometry._arrays import finite_rows

    points = rng.normal(size=(1000, 3))
    points[rng.choice(1000, 50, replace=False), rng.integers(0, 3, 50)] = np.nan
    np.testing.assert_array_equal(finite_rows(points), np.isfinite(points).all(axis=1))
    valid = points[np.isfinite(points).all(axis=1)]
    low, high = PointCloud(points).bounds_mm()
    np.testing.assert_array_equal(low, valid.min(axis=0))
    np.testing.assert_array_equal(high, valid.max(axis=0))
