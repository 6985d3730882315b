"""Shared fixtures. Real motion capture is read from ``../shared/mocap`` beside the repository
(never copied into it); tests that need it skip with the reason when it is absent."""

from __future__ import annotations

import csv
import os
from pathlib import Path

# One BLAS thread: the predictors multiply many small matrices, for which threaded OpenBLAS on
# a 2-core machine is slower, and much slower when tests run beside other work.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import pytest  # noqa: E402  (after the BLAS thread settings above)

REPO = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("VARIMO_MOCAP", REPO.parent / "shared" / "mocap")).resolve()


def mocap_path(*parts: str) -> Path:
    """Path into the shared mocap folder; skips the test when the file is not there."""
    p = MOCAP.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real mocap not available: {p} is absent (set VARIMO_MOCAP or place "
                    "../shared/mocap beside the repository)")
    return p


@pytest.fixture(scope="session")
def mocap() -> Path:
    """The shared mocap folder (skips when absent)."""
    return mocap_path()


def manifest_rows() -> list[dict[str, str]]:
    """Rows of MANIFEST.tsv for the motion files (empty when the folder is absent)."""
    m = MOCAP / "MANIFEST.tsv"
    if not m.exists():
        return []
    with open(m, newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh, delimiter="\t"))
    return [r for r in rows if r["file"].lower().endswith((".bvh", ".amc"))]
