"""File I/O: the only part of asbuilt that knows file formats and foreign conventions.

=================  ==============================================  ===================================
what               read                                            write
=================  ==============================================  ===================================
images             :func:`read_image` PNG JPEG TIFF BMP WebP        :func:`write_image`
point clouds       :func:`read_point_cloud` PLY PCD XYZ/CSV/TXT     :func:`write_point_cloud`
                   E57
meshes             :func:`read_mesh` STL OBJ PLY OFF 3MF GLB/glTF   :func:`write_mesh` (no glTF text)
CAD (exact B-rep)  :func:`read_cad` STEP IGES -> ``CadPart``        :func:`write_step`
=================  ==============================================  ===================================

Everything returned is in millimetres (float64). Units are declared by the caller (``units=``),
never guessed; a file whose size looks ~1000x off for its declared units gets a
:class:`~asbuilt.errors.UnitsWarning` naming ``--units``. STEP, IGES and 3MF carry their own unit,
which is used unless ``units`` overrides it. Every failure to read (missing, empty, truncated,
corrupt or wrong-format file) is an :class:`~asbuilt.errors.InputError` that names the file; every
write is atomic (:func:`atomic_write`).

Importing this package loads no engine: Open3D, trimesh, OCP/build123d, pye57, plyfile, OpenCV and
Pillow are imported inside the functions that use them.
"""

from asbuilt.io.atomic import atomic_path, atomic_write, atomic_write_bytes, atomic_write_text
from asbuilt.io.cad import CAD_READ_FORMATS, CAD_WRITE_FORMATS, read_cad, tessellate, tessellation_cache_dir, write_step
from asbuilt.io.images import IMAGE_READ_FORMATS, IMAGE_WRITE_FORMATS, read_image, write_image
from asbuilt.io.meshes import MESH_READ_FORMATS, MESH_WRITE_FORMATS, read_mesh, write_mesh
from asbuilt.io.pointclouds import (
    POINT_CLOUD_READ_FORMATS,
    POINT_CLOUD_WRITE_FORMATS,
    read_point_cloud,
    write_point_cloud,
)

__all__ = [
    "CAD_READ_FORMATS",
    "CAD_WRITE_FORMATS",
    "IMAGE_READ_FORMATS",
    "IMAGE_WRITE_FORMATS",
    "MESH_READ_FORMATS",
    "MESH_WRITE_FORMATS",
    "POINT_CLOUD_READ_FORMATS",
    "POINT_CLOUD_WRITE_FORMATS",
    "atomic_path",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "read_cad",
    "read_image",
    "read_mesh",
    "read_point_cloud",
    "tessellate",
    "tessellation_cache_dir",
    "write_image",
    "write_mesh",
    "write_point_cloud",
    "write_step",
]
