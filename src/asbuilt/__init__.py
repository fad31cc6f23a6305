"""asbuilt: vision-based dimensional inspection and reverse engineering.

The public API. Importing it is cheap: heavy engines (open3d, OCP/build123d, pycolmap) load only
when a function that needs them is called.
"""

from asbuilt._version import __version__
from asbuilt.errors import (
    AsbuiltError,
    AsbuiltWarning,
    CalibrationError,
    DetectionError,
    ImageQualityError,
    InputError,
    InvalidValueError,
    ReconstructionError,
    RegistrationError,
    SegmentationError,
    UnitsWarning,
)
from asbuilt.frames import Rigid3
from asbuilt.geometry import Arc2D, CameraIntrinsics, Circle2D, Line2D, Mesh, PointCloud, Profile2D

__all__ = [
    "Arc2D",
    "AsbuiltError",
    "AsbuiltWarning",
    "CalibrationError",
    "CameraIntrinsics",
    "Circle2D",
    "DetectionError",
    "ImageQualityError",
    "InputError",
    "InvalidValueError",
    "Line2D",
    "Mesh",
    "PointCloud",
    "Profile2D",
    "ReconstructionError",
    "RegistrationError",
    "Rigid3",
    "SegmentationError",
    "UnitsWarning",
    "__version__",
]
