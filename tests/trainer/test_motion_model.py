"""Both motion models (the phase model and the paper's equation (2)) end to end on real CMU 07
walks: train, save, load, sample.

Small models (4 takes, small M, strided rows) keep the file near a minute a model; the
properties checked are those of issue 4: no NaN, feet on the floor, variants that differ from
each other and from every training take while staying in the training range, determinism, and
clear errors for damaged model files. The phase model's motion quality is checked on full
models in ``tests/runtime/test_natural_motion.py``.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime import load
from varimo.runtime.errors import FormatError
from varimo.runtime.kinematics import end_site_positions, forward_kinematics
from varimo.runtime.model_file import read_model_file, write_model_file

TAKES = ["07_01", "07_02", "07_03", "07_06"]
FAST = dict(n_inducing=16, stride=8, max_iter=60)
#: two module trainings and four tiny ones: over a minute in all (the fast subset leaves it out)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def takes():
    from varimo.trainer.takes import load_takes

    return load_takes([mocap_path("cmu-daz-bvh", "07", f"{t}.bvh") for t in TAKES])


@pytest.fixture(scope="module", params=["phase", "paper"])
def trained(request, takes, tmp_path_factory):
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.trainer import Trainer

    trainer = Trainer(TrainOptions(dynamics=request.param, **FAST)).fit(takes)
    model, rows = trainer.model_, trainer.summary_
    path = tmp_path_factory.mktemp("model") / "walk.npz"
    trainer.save(path)
    return path, model, rows


@pytest.fixture(scope="module")
def variants(trained):
    model = load(trained[0])
    return model, model.sample(4, int(6 * model.fps), seed=3)


def test_training_fits_every_unit_and_case(trained):
    _, model, rows = trained
    cases = {(r.unit, r.case) for r in rows}
    if model.dynamics == "phase":
        # one SLFM per unit (case 0), on the strided frames of the takes and their copies
        assert cases == {(u.name, 0) for u in model.units}
        assert all(r.rows > 200 for r in rows)
    else:
        for u in model.units:
            for c in (2, 3, 4):
                assert (u.name, c) in cases
        # t = 1, 2, 3 train on one row per take; t > 3 on thousands of strided rows
        assert all(r.rows == len(TAKES) for r in rows if r.case < 4)
        assert all(r.rows > 200 for r in rows if r.case == 4)
    assert all(np.isfinite(r.lml) for r in rows)
    held = model.header["held_dofs"]
    assert any(h.startswith("rIndex1.") for h in held)  # fingers are held at their mean
    assert not any(h.startswith("rThigh.") for h in held)


def test_samples_are_finite_and_feet_are_on_the_floor(variants):
    model, v = variants
    assert v.root_translation.shape == (4, int(6 * model.fps), 3)
    assert v.rotations.shape[2:] == (model.n_joints, 4)
    assert np.all(np.isfinite(v.rotations)) and np.all(np.isfinite(v.root_translation))
    np.testing.assert_allclose(np.linalg.norm(v.rotations, axis=-1), 1.0, atol=1e-9)
    pos, wr = forward_kinematics(model.skeleton, v.rotations, v.root_translation)
    ends = end_site_positions(model.skeleton, wr, pos)
    feet = list(model.feet)
    tips = [e for e, p in enumerate(model.skeleton.end_site_parents) if p in feet]
    lowest = np.minimum(pos[..., feet, 1].min(-1), ends[..., tips, 1].min(-1))
    # The foot handling (the paper's offline clean-up, or the phase model's streamed lock)
    # keeps every planted foot point at or above y = 0 (1 mm for round-off) and a swinging
    # toe at most 2 cm below it (the lock lifts only locked feet' toes); in the levelled takes
    # the lowest foot point rests on y = 0 and a planted ankle 4 cm above it, so a median
    # lowest point under 5 cm means the variants walk on the floor, not above it.
    assert lowest.min() > (-1e-3 if model.dynamics == "paper" else -0.02)
    assert np.median(lowest) < 0.05


def test_variants_differ_from_each_other_and_from_the_takes_but_stay_in_range(trained,
                                                                                variants, takes):
    from varimo.trainer.dataset import prepare
    from varimo.trainer.evaluate.dtw import nearest_take_dtw, pairwise_dtw
    from varimo.trainer.evaluate.features import features_of
    from varimo.trainer.evaluate.naturalness import out_of_range_fraction

    model, v = variants
    train = prepare(takes).motions
    motions = v.motions()
    fv, ft = features_of(motions), features_of(train)
    # Distances on the evaluation's frame features after time alignment: a replay of a take
    # scores 0 and two different captured walks score about 0.4-0.6 (docs/evaluation.md), so
    # 0.1 separates "a new variant" from "a copy" with a wide margin.
    assert pairwise_dtw(fv) > 0.1
    assert nearest_take_dtw(ft, fv).min() > 0.1
    # at most 2 % of DOF-frames outside the takes' range widened by 5 degrees
    assert out_of_range_fraction(train, motions, margin=np.radians(5.0)) < 0.02


def test_same_seed_same_frames_and_a_variant_alone(trained):
    model = load(trained[0])
    a = model.sample(3, 60, seed=11)
    b = model.sample(3, 60, seed=11)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.root_translation, b.root_translation)
    c = model.sample(3, 60, seed=12)
    assert np.abs(c.rotations - a.rotations).max() > 1e-3
    alone = model.sample(1, 60, seed=11, first_agent=2)
    # counter-based draws and fixed-size agent chunks: variant 2 alone is bit-identical
    np.testing.assert_array_equal(alone.rotations[0], a.rotations[2])
    if model.dynamics == "paper":
        still = model.sample(2, 60, seed=11, variation=0.0)
        np.testing.assert_allclose(still.rotations[0], still.rotations[1], atol=1e-12)
    else:
        # variation 0: every agent walks at the takes' mean pace, each at its own place in the
        # cycle, on the mean dynamics: its residual starts at 0 and stays within the takes'
        # residual spread (root mean square over the entries; measured 0.5 on this small
        # model: a residual that drifted or blew up would be several spreads away)
        from varimo.runtime.plan import Plan
        from varimo.runtime.random import agent_keys
        from varimo.runtime.rows import pad
        from varimo.runtime.state import State
        from varimo.runtime.stepper import step

        plan = Plan.build(model)
        spec = model.phase
        s = State.start(model, pad(agent_keys(11, 2)), variation=0.0)
        sd = np.sqrt(np.diag(spec.start_cov))
        for t in range(int(2 * model.fps)):
            step(plan, s, int(plan.frame_cases(np.array([t]))[0]))
            assert np.all(s.log_rate == spec.clock.log_rate_mean)
            d = s.hist[:2, spec.start_index] / np.maximum(sd, 1e-9)
            assert np.sqrt(np.mean(d * d)) < 1.0
        assert s.phase[0] != s.phase[1]


@pytest.mark.parametrize("dynamics", ["phase", "paper"])
def test_training_is_reproducible_byte_for_byte(dynamics, tiny_model, tmp_path):
    """The same takes and seed give the same file, byte for byte; another seed gives other
    fitted parameters (so the byte comparison is not of files that could not differ). Tiny
    fits (tests/conftest.py TINY): the seed's paths (inducing points, restarts, augmentation)
    are the same at any size."""
    from tests.conftest import train_tiny

    first = tiny_model(dynamics)
    again = train_tiny(tmp_path / "again.npz", dynamics, seed=0)
    assert again.read_bytes() == first.read_bytes()
    other = tiny_model(dynamics, seed=1)
    a, b = read_model_file(first)[1], read_model_file(other)[1]
    assert sorted(a) == sorted(b)
    steady = "u0/c0/W" if dynamics == "phase" else "u0/c4/W"  # the first unit's mixing matrix
    assert a[steady].shape == b[steady].shape
    assert not np.array_equal(a[steady], b[steady])
    assert not all(np.array_equal(a[k], b[k]) for k in a)


def _rewrite(src: Path, dst: Path, edit) -> Path:
    header, arrays = read_model_file(src)
    edit(header, arrays)
    write_model_file(dst, header, arrays)
    return dst


def test_damaged_model_files_give_clear_errors(trained, tmp_path):
    path = trained[0]
    data = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(FormatError, match="trunc.npz"):
        load(tmp_path / "trunc.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(FormatError, match="not a varimo model file"):
        load(tmp_path / "junk.npz")
    # a take given where a model belongs: say what it is, never NumPy's allow_pickle advice
    (tmp_path / "07_01.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(FormatError, match="it is a BVH take") as err:
        load(tmp_path / "07_01.bvh")
    assert "pickle" not in str(err.value)
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(FormatError, match="empty"):
        load(tmp_path / "empty.npz")
    with zipfile.ZipFile(tmp_path / "nohead.npz", "w") as zf:
        zf.writestr("x.npy", b"")
    with pytest.raises(FormatError):
        load(tmp_path / "nohead.npz")

    def version(h, a):
        h["version"] = 99

    with pytest.raises(FormatError, match="version 99 is not supported"):
        load(_rewrite(path, tmp_path / "v99.npz", version))

    def drop_array(h, a):
        del a["first/mean"]

    with pytest.raises(FormatError, match="first/mean"):
        load(_rewrite(path, tmp_path / "missing.npz", drop_array))

    def bad_shape(h, a):
        a["config_mean"] = a["config_mean"][:-1]

    with pytest.raises(FormatError, match="config_mean.*shape"):
        load(_rewrite(path, tmp_path / "shape.npz", bad_shape))

    def bad_field(h, a):
        h["fps"] = "fast"

    with pytest.raises(FormatError, match="fps"):
        load(_rewrite(path, tmp_path / "field.npz", bad_field))

    def nan(h, a):
        k = next(n for n in a if n.endswith("/W"))
        a[k] = a[k] * np.nan

    with pytest.raises(FormatError, match="NaN"):
        load(_rewrite(path, tmp_path / "nan.npz", nan))
    header, _ = read_model_file(path)
    assert json.dumps(header)  # the header is plain JSON, readable without varimo
