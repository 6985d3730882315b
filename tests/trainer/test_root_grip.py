"""``calibrate.root_grip``: the takes' mean stance weight, which the planted root's blend
towards the stance foot is scaled by (``runtime.footlock.FootLock.root_from_feet``).

Known answers on real takes: a walk stands on a foot in nearly every frame, a run in about
half (its flight phases). The CMU Daz conversions share one skeleton, so the bundled walk
model's legs and contact thresholds read both.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from tests.conftest import REPO, mocap_path
from varimo.runtime.model import load
from varimo.trainer.calibrate import root_grip
from varimo.trainer.dataset import prepare
from varimo.trainer.takes import load_takes

SAMPLE = REPO / "samples" / "cmu07_walk.npz"


def _takes(subject: str, n: int):
    folder = mocap_path("cmu-daz-bvh", subject)
    return prepare(load_takes(sorted(str(p) for p in folder.glob("*.bvh"))[:n])).motions


@pytest.fixture(scope="module")
def walk_model():
    return load(SAMPLE)


def test_a_walk_stands_and_a_run_flies_half_the_time(walk_model):
    walk = root_grip(walk_model, _takes("07", 4))
    run = root_grip(walk_model, _takes("09", 4))
    # the shared sets read 0.96 (walks) and 0.50 (runs) over their training takes; a flight
    # share is 1 - grip, and a walk has none
    assert 0.9 <= walk <= 1.0
    assert 0.35 <= run <= 0.65


def test_without_legs_the_grip_is_one(walk_model):
    m = replace(walk_model, feet=(), foot_rest_height=np.zeros(0))
    assert root_grip(m, _takes("07", 1)) == 1.0


def test_the_trainer_stores_the_walks_grip(tiny_model):
    # two CMU 07 walks: the header carries the grip the runtime reads, a walk's near 1
    m = load(tiny_model())
    assert m.header["feet"]["root_grip"] == m.root_grip
    assert 0.9 <= m.root_grip < 1.0
