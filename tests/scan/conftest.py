"""Fixtures of the structured-light tests: the small rendered rigs of ``_rigs.py``."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest


def _load_rigs() -> ModuleType:
    # tests run with --import-mode=importlib (no package on sys.path): load the helper by its path
    name = "asbuilt_scan_test_rigs"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("_rigs.py"))
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def rigs() -> ModuleType:
    """The rig builders (``sphere_rig``, ``rig_cameras``, ...)."""
    return _load_rigs()


@pytest.fixture(scope="session")
def rig(rigs: ModuleType):  # type: ignore[no-untyped-def]
    """Camera + projector looking at a 60 mm sphere on a table, ray cast once."""
    return rigs.sphere_rig()
