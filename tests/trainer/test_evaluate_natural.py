"""Issue 11's figures of a set of motions and their targets (varimo.trainer.evaluate.natural,
.targets)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from varimo.trainer.evaluate.natural import NaturalReference
from varimo.trainer.evaluate.synthetic import noise_motion, toy_walks
from varimo.trainer.evaluate.targets import judge, verdict_text


@functools.cache
def _reference() -> NaturalReference:
    return NaturalReference.build(toy_walks(6, 0), toy_walks(3, 1))


def test_the_takes_figures_are_their_own() -> None:
    ref = _reference()
    takes = ref.score(ref.train, two_sample=False)
    assert "one_nn_train" not in takes
    # the takes against themselves: amplitude 1 for every DOF, nothing out of range, no step
    # beyond their own largest, and every chunk found in the bank (distance 0, up to the
    # rounding of frame distances from a Gram matrix: about 1e-8, so 1e-6)
    for key in ("amplitude_q10", "amplitude_median", "amplitude_q90"):
        assert takes[key] == pytest.approx(1.0, rel=1e-12)
    assert takes["out_of_range_max"] == 0.0 and takes["steps_over"] == 0.0
    assert takes["nearest_take_dtw"] == pytest.approx(0.0, abs=1e-6)
    # the toy process: 0.9-1.1 Hz, 1.0-1.3 m/s (a 3-s take is 2.7-3.3 cycles)
    assert 1 / 1.1 <= takes["gait_period_s"] <= 1 / 0.9
    assert 1.0 <= takes["speed_m_s"] <= 1.3
    assert takes["pairwise_dtw"] > 0


def test_copies_and_noise() -> None:
    ref = _reference()
    copies = ref.score(ref.train)
    assert copies["one_nn_train"] == 0.5  # identical sequences are one (two_sample.py)
    # copying shows here too (0 up to the rounding above)
    assert copies["nearest_take_dtw"] == pytest.approx(0.0, abs=1e-6)
    noise = ref.score([noise_motion(6.0, seed=s) for s in range(3)])
    assert noise["one_nn_train"] == 1.0 and noise["one_nn_heldout"] == 1.0
    assert noise["out_of_range_max"] > 0.5 and noise["steps_over"] == 3.0
    # random rotations every frame are far from any walk, further than twice a real take is
    assert noise["nearest_take_dtw"] > 2 * ref.score(ref.heldout)["nearest_take_dtw"]


def test_same_process_variants_meet_the_targets() -> None:
    ref = _reference()
    takes, held = ref.score(ref.train, two_sample=False), ref.score(ref.heldout)
    # 12-s variants of the takes' own process: the figures that hold for any sample of it
    row = ref.score(toy_walks(4, 2, seconds=12.0))
    verdicts = {v.target.split(" <=")[0].split(" within")[0]: v for v in
                judge(row, takes, held, kind="cyclic")}
    for name in ("gait period", "speed", "out of pose range, worst variant",
                 "root height of every 10-s window", "contact share"):
        assert verdicts[name].passed, (name, verdicts[name])


def _row(**kw: float) -> dict[str, float]:
    base = dict(one_nn_train=0.6, one_nn_heldout=0.7, one_nn_train_n=40, one_nn_heldout_n=10,
                c2st_train=0.79, out_of_range_max=0.005,
                largest_step_m=0.1, steps_over=0.0, root_height_worst=0.03,
                amplitude_q10=0.9, amplitude_median=1.0, amplitude_q90=1.1, gait_period_s=1.05,
                speed_m_s=1.3, thigh_swing_rad=1.0, slower_foot_m_s=0.25, contact_share=0.32,
                pairwise_dtw=0.9, nearest_take_dtw=0.7)
    base.update(kw)
    return base


TAKES = _row(gait_period_s=1.0, speed_m_s=1.2, slower_foot_m_s=0.2, contact_share=0.4,
             pairwise_dtw=1.0, thigh_swing_rad=1.0)


def _verdicts(row, kind="cyclic", **kw) -> dict[str, str]:
    return {v.target: verdict_text(v) for v in judge(row, TAKES, {"nearest_take_dtw": 0.6},
                                                     kind=kind, **kw)}


def test_judge_reads_the_limits_as_the_issue_states_them() -> None:
    v = _verdicts(_row(), c2st_limit=0.8, still={"thigh_swing_rad": 0.8})
    # on the limits where they are the same literals (inclusive); the cyclic 1-NN limit is
    # 0.65, so 0.7 fails
    expect = {
        "1-NN vs training takes <= 0.65": "PASS",
        "1-NN vs held-out takes <= 0.65": "FAIL",
        "classifier vs training takes <= 0.8": "PASS",
        "out of pose range, worst variant <= 0.5 %": "PASS",
        "root height of every 10-s window within 3 %": "PASS",
        "amplitude per DOF 0.9-1.1x (10-90 % of DOFs)": "PASS",
        "gait period within 10% of takes' 1.00 s": "PASS",
        "speed within 10% of takes' 1.20 m/s": "PASS",
        "variation 0 thigh swing >= 0.8x takes' 1.00 rad": "PASS",
        "slower foot <= takes' 0.20 + 0.05 m/s": "PASS",
        "contact share within 0.1 of takes' 0.40": "PASS",
        "pairwise DTW >= 0.9x takes' 1.000": "PASS",
        "nearest-take DTW > held-out takes' 0.600": "PASS",
    }
    assert {k: v[k] for k in expect} == expect
    bad = _verdicts(_row(steps_over=1.0, amplitude_q10=0.89, contact_share=0.51, speed_m_s=1.0,
                         nearest_take_dtw=0.6, one_nn_train=math.nan))
    expect = {
        "largest joint step <= takes' 0.100 m": "FAIL",
        "amplitude per DOF 0.9-1.1x (10-90 % of DOFs)": "FAIL",
        "contact share within 0.1 of takes' 0.40": "FAIL",
        "speed within 10% of takes' 1.20 m/s": "FAIL",
        "nearest-take DTW > held-out takes' 0.600": "FAIL",  # equal is copying-close
        "1-NN vs training takes <= 0.65": "n/a",
    }
    assert {k: bad[k] for k in expect} == expect
    # too few windows for the 1-NN test to mean anything (two hops: 6): not judged
    few = _verdicts(_row(one_nn_heldout_n=6, one_nn_heldout=0.2))
    assert few["1-NN vs held-out takes <= 0.65"] == "n/a"


def test_one_shot_actions_have_their_own_limits() -> None:
    v = _verdicts(_row(one_nn_heldout=0.75, gait_period_s=2.0),
                  kind="one-shot", still={"thigh_swing_rad": 0.1})
    assert v["1-NN vs held-out takes <= 0.75"] == "PASS"
    # no cycle, no travelling speed and no walking on at variation 0 to judge
    assert v["gait period within 10% of takes' 1.00 s"] == "n/a"
    assert v["variation 0 thigh swing >= 0.8x takes' 1.00 rad"] == "n/a"
    assert not any(k.startswith("classifier") for k in v)  # no limit given
    with pytest.raises(ValueError, match="kind"):
        judge(_row(), TAKES, kind="walk")
    assert np.isfinite(_row()["one_nn_train"])
