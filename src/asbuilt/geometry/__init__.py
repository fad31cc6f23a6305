"""Value types passed between stages: cameras, point clouds, meshes, planar profiles (all in mm)."""

from asbuilt.geometry.camera import CameraIntrinsics
from asbuilt.geometry.mesh import Mesh
from asbuilt.geometry.pointcloud import PointCloud
from asbuilt.geometry.profile import Arc2D, Circle2D, Line2D, Profile2D

__all__ = ["Arc2D", "CameraIntrinsics", "Circle2D", "Line2D", "Mesh", "PointCloud", "Profile2D"]
