"""``Trainer`` (the estimator contract: ``fit`` returns self, learned state ends in ``_``) and
the independent-GP baseline on the same pipeline, on real CMU 07 walks."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime.errors import VarimoError
from varimo.trainer.options import TrainOptions
from varimo.trainer.trainer import IndependentGPTrainer, Trainer

SMALL = TrainOptions(fps=30, n_inducing=8, stride=8, max_iter=30)


@pytest.fixture(scope="module")
def walks():
    from varimo.trainer.takes import load_takes

    return load_takes([mocap_path("cmu-daz-bvh", "07", f"07_{i:02d}.bvh") for i in (1, 2, 3, 6)])


@pytest.fixture(scope="module")
def gp(walks):
    # asking for the SLFM does not matter: the baseline always trains independent GPs
    return IndependentGPTrainer(TrainOptions(**{**SMALL.__dict__, "independent": False})).fit(
        walks[:3], heldout=walks[3:])


@pytest.fixture(scope="module")
def slfm(walks):
    return Trainer(SMALL).fit(walks[:3], heldout=walks[3:])


def _steady(model) -> str:
    """The case of the steady-state fits: 0 for the phase model (one per unit), 4 (t > 3) for
    the paper's equation (2)."""
    return "c0" if model.header_.get("dynamics", {}).get("kind") == "phase" else "c4"


def _mixing(model, unit: int) -> np.ndarray:
    return model.arrays_[f"u{unit}/{_steady(model)}/W"]


def test_gp_baseline_is_the_pipeline_with_independent_outputs(gp, slfm) -> None:
    assert gp.options.independent and not slfm.options.independent
    assert gp.header_["provenance"]["options"]["independent"] is True
    # the same units and inputs as the SLFM: only the regression model differs
    assert [u["unit"] for u in gp.header_["units"]] == [u["unit"] for u in slfm.header_["units"]]
    for u in gp.header_["units"]:
        c = _steady(gp)
        assert np.array_equal(gp.arrays_[f"u{u['unit']}/{c}/inputs"],
                              slfm.arrays_[f"u{u['unit']}/{c}/inputs"])
    # independent GPs: each output has its own latent (W diagonal); the SLFM mixes them
    w_gp = _mixing(gp, 0)
    w_slfm = _mixing(slfm, 0)
    off = ~np.eye(w_gp.shape[0], w_gp.shape[1], dtype=bool)
    assert np.abs(w_gp[off]).max() == 0.0
    assert np.abs(w_slfm[off]).max() > 1e-3


def test_gp_baseline_samples_are_finite_and_deterministic(gp, walks) -> None:
    j = walks[0].skeleton.n_joints
    roots, rots = gp.sample(3, 40, seed=2)
    assert roots.shape == (3, 40, 3) and rots.shape == (3, 40, j, 4)
    assert np.isfinite(roots).all() and np.isfinite(rots).all()
    again = gp.sample(3, 40, seed=2)
    np.testing.assert_array_equal(roots, again[0])
    np.testing.assert_array_equal(rots, again[1])
    assert np.abs(gp.sample(3, 40, seed=3)[1] - rots).max() > 1e-3
    motions = gp.to_motions(roots, rots)
    assert [m.name for m in motions] == ["gp_000", "gp_001", "gp_002"]
    assert motions[0].fps == pytest.approx(30.0)


def test_heldout_nlpd_per_unit_is_finite(gp, slfm) -> None:
    for model in (gp, slfm):
        per = model.heldout_nlpd()
        assert set(per) == {u["name"] for u in model.header_["units"]}
        assert all(np.isfinite(v) for v in per.values())


def test_unfitted_trainer_refuses_to_sample_or_save(tmp_path) -> None:
    fresh = IndependentGPTrainer()
    for use in (lambda: fresh.sample(1, 10), lambda: fresh.save(tmp_path / "m.npz"),
                lambda: fresh.fps):
        with pytest.raises(VarimoError, match=r"IndependentGPTrainer is not fitted.*fit\(takes\)"):
            use()
    assert fresh.heldout_nlpd() == {} and not (tmp_path / "m.npz").exists()
    assert not [k for k in vars(fresh) if k.endswith("_")]  # nothing learned before fit


def test_fit_returns_the_trainer_and_save_writes_its_model(slfm, walks, tmp_path) -> None:
    from varimo.runtime import load

    assert type(slfm) is Trainer  # the fixture holds what fit returned
    learned = {k for k in vars(slfm) if k.endswith("_")}
    assert learned == {"model_", "header_", "arrays_", "summary_", "levelling_", "left_out_",
                       "odd_"}
    assert len(slfm.levelling_) == 3 and slfm.left_out_ == []
    path = slfm.save(tmp_path / "walk.npz")
    back = load(path)
    assert back.header["provenance"]["takes"] == [m.name for m in walks[:3]]
    v1, v2 = back.sample(1, 30, seed=1), slfm.model_.sample(1, 30, seed=1)
    np.testing.assert_array_equal(v1.rotations, v2.rotations)


_CALIBRATED = """
import sys
from tests.conftest import TINY_TAKES, mocap_path
from varimo.trainer import Trainer, TrainOptions, load_takes
takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])
opts = TrainOptions(n_inducing=8, stride=16, max_iter=10, calibrate=1)
Trainer(opts).fit(takes).save(sys.argv[1])
"""


@pytest.mark.slow  # two calibrated trainings in subprocesses
def test_the_model_file_does_not_depend_on_the_blas_thread_count(tmp_path) -> None:
    # the calibration samples the model, which amplifies rounding: with OpenBLAS on two
    # threads the same takes and seed gave another file than on one (a machine's core count
    # or a Dask worker's one-thread setting changed the model)
    import os
    import subprocess
    import sys

    from tests.conftest import REPO

    mocap_path("cmu-daz-bvh", "07")
    files = []
    for threads in ("1", "2"):
        out = tmp_path / f"blas{threads}.npz"
        env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads,
               "PYTHONPATH": str(REPO)}
        subprocess.run([sys.executable, "-c", _CALIBRATED, str(out)], env=env, check=True,
                       capture_output=True, timeout=300)
        files.append(out.read_bytes())
    assert files[0] == files[1]
