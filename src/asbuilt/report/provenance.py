"""Provenance of a run: what produced a result, from which inputs, with which options."""

from __future__ import annotations

import hashlib
import platform
import subprocess
from collections.abc import Iterable, Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from asbuilt import __version__

__all__ = ["provenance", "sha256_of"]

_ENGINES = ("numpy", "scipy", "open3d-cpu", "opencv-contrib-python-headless", "trimesh", "build123d",
            "cadquery-ocp-novtk", "shapely", "ezdxf", "small-gicp")


def sha256_of(path: str | Path, *, block: int = 1 << 20) -> str:
    """Hex SHA-256 of a file, read in blocks."""
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(block):
            digest.update(chunk)
    return digest.hexdigest()


def _git_commit() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def _versions(names: Iterable[str]) -> dict[str, str]:
    found = {}
    for name in names:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return found


def provenance(*, inputs: Mapping[str, str | Path], options: Mapping[str, Any], seconds: float,
               timings: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The ``provenance`` object of every asbuilt JSON output.

    Parameters
    ----------
    inputs : mapping of role to path
        Files read (``{"scan": ..., "cad": ...}``); each is recorded with its SHA-256.
    options : mapping
        The resolved options (JSON-serialisable values).
    seconds : float
        Wall time of the job.
    timings : mapping of step to seconds, optional
    """
    return {
        "asbuilt": __version__,
        "git_commit": _git_commit(),
        "python": platform.python_version(),
        "engines": _versions(_ENGINES),
        "inputs": {role: {"path": str(Path(p).resolve()), "sha256": sha256_of(p)} for role, p in inputs.items()},
        "options": dict(options),
        "wall_time_s": round(float(seconds), 4),
        "timings_s": {k: round(float(v), 4) for k, v in (timings or {}).items()},
    }
