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
# Fits and bakes run in the test's own process unless a test asks for a Dask cluster
# (tests/distributed): the default would start one whenever the machine looks idle.
os.environ["VARIMO_SCHEDULER"] = "none"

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


#: the tiny model's settings: a smoke setting (seconds per training), not a good model
TINY = dict(n_inducing=8, stride=16, max_iter=10, calibrate=0)
TINY_TAKES = ("07_01.bvh", "07_02.bvh")


def train_tiny(out: Path, dynamics: str = "phase", seed: int = 0) -> Path:
    """Train the tiny model of two CMU 07 walks (``TINY``) and save it to ``out``."""
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])
    out.parent.mkdir(parents=True, exist_ok=True)
    return Trainer(TrainOptions(dynamics=dynamics, seed=seed, **TINY)).fit(takes).save(out)


@pytest.fixture(scope="session")
def tiny_model(tmp_path_factory):
    """``tiny_model(dynamics="phase", seed=0)``: the path of the tiny model (``TINY`` on 07_01
    and 07_02), trained once per session and worker for each (dynamics, seed); tests that only
    need some model file on the CMU skeleton share it instead of training their own. Read it,
    do not write to it."""
    top = tmp_path_factory.mktemp("tiny_model")
    made: dict[tuple[str, int], Path] = {}

    def get(dynamics: str = "phase", seed: int = 0) -> Path:
        if (dynamics, seed) not in made:
            made[dynamics, seed] = train_tiny(top / f"tiny_{dynamics}_{seed}.npz", dynamics, seed)
        return made[dynamics, seed]

    return get
