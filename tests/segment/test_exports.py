"""``asbuilt.segment`` exports the photo segmentation lazily: importing it loads neither OpenCV nor the module."""

from __future__ import annotations

import subprocess
import sys

import pytest


def test_import_loads_no_opencv() -> None:
    code = ("import sys, asbuilt, asbuilt.segment;"
            "print(','.join(m for m in ('cv2', 'asbuilt.segment.image', 'open3d') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""


def test_lazy_names_resolve() -> None:
    import asbuilt.segment as seg
    from asbuilt.segment import image

    for name in ("ImageQuality", "PartMask", "check_image_quality", "segment_parts"):
        assert name in seg.__all__ and name in dir(seg)
        assert getattr(seg, name) is getattr(image, name)
    assert set(seg.__all__) <= set(dir(seg))
    with pytest.raises(AttributeError, match="no_such_name"):
        seg.no_such_name  # noqa: B018
