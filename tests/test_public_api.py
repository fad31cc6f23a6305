"""The public API is what ``__all__`` says, and importing it stays cheap."""

from __future__ import annotations

import subprocess
import sys

import asbuilt


def test_all_names_exist() -> None:
    for name in asbuilt.__all__:
        assert hasattr(asbuilt, name), name
    public = {n for n in dir(asbuilt) if not n.startswith("_") and not isinstance(getattr(asbuilt, n), type(asbuilt))}
    assert public <= set(asbuilt.__all__) | {"annotations"}


def test_import_loads_no_heavy_engine() -> None:
    code = (
        "import sys, asbuilt, asbuilt.io, asbuilt.synth, asbuilt.cli.app;"
        "print(','.join(m for m in ('open3d', 'OCP', 'build123d', 'pycolmap', 'trimesh') if m in sys.modules))"
    )
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert loaded == ""


def test_exit_codes_are_distinct() -> None:
    from asbuilt import errors

    codes = {
        cls.exit_code
        for cls in vars(errors).values()
        if isinstance(cls, type) and issubclass(cls, errors.AsbuiltError) and cls is not errors.InvalidValueError
    }
    codes |= {errors.EXIT_OK, errors.EXIT_USAGE, errors.EXIT_VERDICT_FAIL, errors.EXIT_INTERNAL}
    assert len(codes) == 12
