"""Training does not depend on the runtime backend: calibration samples the model being trained
(``trainer/calibrate.py``), and the compiled backend agrees with NumPy to rounding only, so a
model file would differ with the ``fast`` extra installed unless the trainer pins NumPy."""

from __future__ import annotations

import pytest

from tests.conftest import TINY, TINY_TAKES, mocap_path
from varimo.runtime import backend as bk
from varimo.trainer.options import TrainOptions
from varimo.trainer.takes import load_takes
from varimo.trainer.trainer import Trainer

pytestmark = pytest.mark.mocap
pytest.importorskip("numba", reason="needs the compiled backend to compare the two")


def test_calibrated_model_file_is_the_same_bytes_whatever_the_backend(tmp_path, monkeypatch
                                                                       ) -> None:
    takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])
    # one round of scales and the texture round: both sample the model
    opts = TrainOptions(dynamics="phase", seed=0, **{**TINY, "calibrate": 1})
    files = {}
    for name in ("compiled", "numpy"):
        monkeypatch.setenv(bk.ENV, name)
        files[name] = Trainer(opts).fit(takes).save(tmp_path / f"{name}.npz").read_bytes()
    assert files["compiled"] == files["numpy"]
