"""The calibration's spread within pieces (``trainer/calibrate.py``, ``calibrate_within``):
``piece_spread`` against a loop over windows, ``piece_frames``' bounds (synthetic sequences),
and the calibration on two real walks."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import TINY, TINY_TAKES, mocap_path
from varimo.trainer.calibrate import PIECE_S, piece_frames, piece_spread


def test_piece_spread_is_the_rms_of_window_spreads():
    rng = np.random.default_rng(0)
    seqs = [rng.normal(size=(n, 3)) * [1.0, 2.0, 0.5] + rng.normal(size=3) * 10
            for n in (50, 73, 20)]
    piece = 20
    var = []
    for s in seqs:  # consecutive windows, a last shorter one dropped
        for k in range(len(s) // piece):
            w = s[k * piece:(k + 1) * piece]
            var.append(((w - w.mean(0)) ** 2).mean(0))
    # the same sums in another order: a few ulps
    np.testing.assert_allclose(piece_spread(seqs, piece), np.sqrt(np.mean(var, 0)),
                               rtol=1e-12)
    # each sequence's own offset (10x the spread) is not in it, as it is in the pooled spread
    assert np.all(piece_spread(seqs, piece) < 0.5 * np.concatenate(seqs).std(0))
    with pytest.raises(ValueError, match="no sequence holds a piece of 80 frames"):
        piece_spread(seqs, 80)


def test_piece_frames_is_the_shortest_take_within_bounds():
    fps = 120.0
    assert piece_frames([400, 297, 513], fps) == 297
    assert piece_frames([4000, 3000], fps) == int(PIECE_S[1] * fps)  # bounded sampling
    assert piece_frames([400, 100], fps) is None  # under PIECE_S[0] seconds: pooled


@pytest.mark.mocap
def test_calibrating_within_pieces_measures_the_spread_there():
    """Two tiny walks (2.6 and 2.7 s, so the piece is the shorter): calibrated within pieces,
    the model's own sampled spread there ends nearer its target than where it started, and
    its scales are not the pooled calibration's (the pooled target holds the two takes'
    offsets from each other)."""
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])
    fits = {}
    for within in (True, False):
        opts = TrainOptions(dynamics="phase", seed=0, calibrate_within=within,
                            **{**TINY, "calibrate": 2})
        fits[within] = Trainer(opts).fit(takes)
    # sampled / target before each round: 0.55, then 0.85 measured
    ratios = fits[True].header_["provenance"]["calibration"]
    assert abs(np.log(ratios[-1])) < abs(np.log(ratios[0]))
    scales = [np.concatenate([v for k, v in sorted(f.arrays_.items()) if k.endswith("/scale")])
              for f in (fits[True], fits[False])]
    assert not np.allclose(scales[0], scales[1], rtol=1e-3)
