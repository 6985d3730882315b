"""A non-finite frame raises a ``NumericalError`` naming the unit and the frame (issue 17), on
the clip path (``clips.sample_raw`` behind ``Model.sample``) and on the crowd's
(``Crowd.step``). The models are the tiny paper model and the bundled phase model with one
unit's predictor broken in memory (a file with such values is refused at load), so that its
outputs overflow: for the paper model only its case-4 predictor, so the frames before the
fourth are finite and the error comes mid-sample."""

from __future__ import annotations

import dataclasses

import pytest

from varimo.runtime.crowd import Crowd
from varimo.runtime.errors import NumericalError
from varimo.runtime.model import load

#: a predictor's output scale times this overflows float64 (1.8e308) for any output of
#: magnitude above 1.8: the unit's draws become inf or NaN at once
OVERFLOW = 1e308

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the overflow itself


def _broken(model, name: str, case: int):
    """``model`` with unit ``name``'s predictor of ``case`` scaled to overflow."""
    unit = next(u for u in model.units if u.name == name)
    p = unit.predictors[case]
    bad = dataclasses.replace(unit, predictors={
        **unit.predictors, case: dataclasses.replace(p, y_scale=p.y_scale * OVERFLOW)})
    return dataclasses.replace(model, units=tuple(bad if u is unit else u for u in model.units))


@pytest.fixture(scope="module")
def paper(tiny_model):
    return load(tiny_model("paper"))


def _raises(fn, match: str) -> str:
    with pytest.raises(NumericalError, match=match) as ei:
        fn()
    return str(ei.value)


@pytest.mark.parametrize("name", ["lShin", "hip"])
def test_clip_error_names_the_unit_and_the_frame(paper, name):
    """Case 4 is t > 3: frames 0-2 are finite, frame 3 is the first that overflows."""
    model = _broken(paper, name, 4)
    j = model.skeleton.names.index(name)
    what = "the root" if j == 0 else f"joint {j}"
    _raises(lambda: model.sample(2, 8, feet="clean"),
            rf"from unit '{name}' \({what}\) in the model's frames at frame 3 of variant 0")


def test_crowd_error_names_the_unit_and_the_frame(paper):
    model = _broken(paper, "rForeArm", 4)
    crowd = Crowd(model, 3, warmup=0)
    for _ in range(3):
        crowd.step()  # frames 0-2: cases 1-3, finite
    _raises(crowd.step, r"from unit 'rForeArm' \(joint \d+\) in agent 0's frame 3 ")


def test_phase_model_error_names_the_unit(sample_model):
    """The phase model's one predictor per unit runs from frame 1; ``Model.sample`` streams a
    crowd, so the clip and the crowd raise the same message."""
    model = _broken(sample_model, "lShin", 0)
    msg = r"from unit 'lShin' \(joint 41\) in agent 0's frame 1 "
    _raises(lambda: model.sample(2, 5), msg)
    crowd = Crowd(model, 2)
    crowd.step()
    _raises(crowd.step, msg)
