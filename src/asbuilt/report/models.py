"""Pydantic models of asbuilt's JSON outputs (the contracts). ``model_json_schema()`` documents them."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["AlignmentModel", "DeviationModel", "InspectionModel", "ToleranceModel"]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class AlignmentModel(_Strict):
    """How the scan was put into the CAD frame."""

    scan_to_cad: list[list[float]] = Field(description="4x4 row-major matrix of cad_from_scan (mm)")
    rmse_mm: float = Field(description="RMS distance of inlier scan points to the CAD after alignment")
    fitness: float = Field(description="share of scan points within inlier_mm of the CAD, 0-1")
    ambiguous: bool = Field(description="distinct poses fit equally well (symmetric part); the lowest-deviation kept")
    method: str
    confidence: float = Field(description="0-1: fitness times the margin over the best distinct alternative")
    iterations: int
    inlier_mm: float
    sigma_mm: float
    candidates_tried: int
    warnings: list[str]


class DeviationModel(_Strict):
    """Statistics of the signed deviations (mm; positive = excess material)."""

    count: int
    excluded: int
    min_mm: float
    max_mm: float
    mean_mm: float
    std_mm: float
    rms_mm: float
    hausdorff_mm: float
    hausdorff_symmetric_mm: float | None
    p05_mm: float
    p50_mm: float
    p95_mm: float
    p99_mm: float
    within_tolerance_pct: float | None


class ToleranceModel(_Strict):
    upper_mm: float
    lower_mm: float


class InspectionModel(_Strict):
    """``inspection.json``: the result of ``asbuilt inspect``."""

    schema_: Literal["asbuilt.inspection/1"] = Field("asbuilt.inspection/1", alias="schema")
    alignment: AlignmentModel
    deviation: DeviationModel
    tolerance: ToleranceModel | None
    verdict: Literal["pass", "fail"] | None
    faces: list[dict[str, Any]]
    coverage: dict[str, Any]
    cleanup: dict[str, Any]
    method: dict[str, Any]
    warnings: list[str]
    provenance: dict[str, Any]

    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)

    def to_json(self) -> str:
        """The JSON text, with ``schema`` first and no NaN (NaN is not JSON)."""
        return self.model_dump_json(by_alias=True, indent=2)
