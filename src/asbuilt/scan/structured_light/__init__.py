"""Structured-light scanning with a camera and a projector.

=================  ==========================================================================
module             what
=================  ==========================================================================
``patterns``       pattern sequences (Gray code, + phase shift, static grid) and ``patterns.json``
``capture``        capture folders, the capture loop (camera + projector protocols)
``decode``         camera pixel -> projector pixel, validity / shadow / saturation masks, unwrapping
=================  ==========================================================================

Importing this package loads no engine (OpenCV and Open3D load inside the functions that use them).
"""

from asbuilt.scan.structured_light.capture import Capture, load_capture, read_manifest, run_capture
from asbuilt.scan.structured_light.decode import Decoded, DecodeOptions, decode_capture
from asbuilt.scan.structured_light.patterns import (
    PATTERN_KINDS,
    PatternEntry,
    PatternSequence,
    kamino_phase_sequence,
    make_patterns,
    opencv_graycode_sequence,
)

__all__ = [
    "PATTERN_KINDS",
    "Capture",
    "DecodeOptions",
    "Decoded",
    "PatternEntry",
    "PatternSequence",
    "decode_capture",
    "kamino_phase_sequence",
    "load_capture",
    "make_patterns",
    "opencv_graycode_sequence",
    "read_manifest",
    "run_capture",
]
