"""Fixtures of the registration tests: the CAD parts and scan helpers of ``_parts.py``."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

import pytest


def _load_parts() -> ModuleType:
    # tests run with --import-mode=importlib (no package on sys.path): load the helper by its path;
    # benchmarks/register_bench.py loads the same file the same way
    spec = importlib.util.spec_from_file_location("asbuilt_register_test_parts", Path(__file__).with_name("_parts.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def parts() -> ModuleType:
    """The module of CAD builders (box, cube, cylinder, l_bracket, plate_with_holes) and scan helpers."""
    return _load_parts()
