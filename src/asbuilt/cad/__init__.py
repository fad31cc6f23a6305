"""CAD: nominal parts with their exact B-rep (read by :func:`asbuilt.io.read_cad`), solids, exports.

Importing this package is cheap: build123d/OCP load only inside the functions that need them.
"""

from asbuilt.cad.part import CadPart

__all__ = ["CadPart"]
