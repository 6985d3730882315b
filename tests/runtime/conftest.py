"""Fixtures of the runtime tests: two small models trained once per session on six CMU 07
walks at 30 Hz, the phase model (the default, ``crowd_model``) and the paper's equation (2)
(``paper_model``), with their plans. Small settings (M = 8, 30 optimiser iterations) keep the
training under a minute; the tests check mechanics (bit identity, buffers, feet, steering),
not motion quality, which ``tests/trainer/test_natural_motion.py`` checks on full models."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.conftest import mocap_path
from varimo.runtime.model import load
from varimo.runtime.plan import Plan

SMALL = dict(fps=30, n_inducing=8, stride=1, max_iter=30)
SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"


@pytest.fixture(scope="session")
def sample_model():
    """The bundled 120 Hz walk model (``samples/cmu07_walk.npz``), the one users start from."""
    return load(SAMPLE)


def small_model_path(tmp_path_factory, dynamics: str = "phase") -> Path:
    """Train (once per session) and save a small test model; returns its path."""
    out = tmp_path_factory.getbasetemp() / "crowd_model" / f"walk30_{dynamics}.npz"
    if out.exists():
        return out
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    folder = mocap_path("cmu-daz-bvh", "07")
    takes = load_takes([str(folder)])[:6]
    trainer = Trainer(TrainOptions(dynamics=dynamics, **SMALL)).fit(takes)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    trainer.save(tmp)
    tmp.rename(out)
    return out


# the phase model (the default) is ``crowd_model``, the paper's ``paper_model``; each is trained
# once per session and worker, its plan built once
@pytest.fixture(scope="session")
def crowd_model_path(tmp_path_factory) -> Path:
    return small_model_path(tmp_path_factory)


@pytest.fixture(scope="session")
def paper_model_path(tmp_path_factory) -> Path:
    return small_model_path(tmp_path_factory, "paper")


@pytest.fixture(scope="session")
def crowd_model(crowd_model_path):
    return load(crowd_model_path)


@pytest.fixture(scope="session")
def paper_model(paper_model_path):
    return load(paper_model_path)


@pytest.fixture(scope="session")
def plan(crowd_model):
    return Plan.build(crowd_model)


@pytest.fixture(scope="session")
def paper_plan(paper_model):
    return Plan.build(paper_model)


@pytest.fixture(scope="session", params=["phase", "paper"])
def either_model(request, crowd_model, paper_model):
    """Both models in turn, for mechanics that must hold for each."""
    return crowd_model if request.param == "phase" else paper_model
