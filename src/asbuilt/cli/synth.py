"""``asbuilt synth KIND OUTDIR``: write a rendered dataset with its ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from asbuilt.cli import _console
from asbuilt.errors import InputError


def synth_command(
    kind: Annotated[str, typer.Argument(help="Dataset kind: photo, views, rgbd or projector.")],
    outdir: Annotated[Path, typer.Argument(help="Folder to write (replaced when the run succeeds).")],
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed: the same seed gives the same dataset.")] = 0,
    json_output: Annotated[bool, typer.Option("--json", help="Print the dataset summary as JSON on stdout.")] = False,
) -> None:
    """Render a synthetic dataset (images + truth.json) from a seeded scene."""
    from asbuilt.io.rundir import staged_output_dir
    from asbuilt.synth.datasets import DATASET_KINDS, write_dataset

    _console.set_json_mode(json_output)
    if kind not in DATASET_KINDS:
        raise InputError(f"unknown dataset kind {kind!r}", hint=f"use one of: {', '.join(DATASET_KINDS)}")
    with _console.progress(f"rendering {kind}") as progress, staged_output_dir(outdir) as staging:
        summary = write_dataset(kind, staging, seed=seed, progress=progress)
    files = sorted(p.name for p in Path(outdir).iterdir() if not p.name.startswith("."))
    if json_output:
        _console.emit_json({"kind": kind, "outdir": str(Path(outdir).resolve()), "seed": seed, "files": files,
                            **({} if summary is None else {"summary": summary})})
    else:
        _console.info(f"wrote {len(files)} files to {outdir} (truth in {Path(outdir) / 'truth.json'})")
