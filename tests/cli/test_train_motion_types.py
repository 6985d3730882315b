"""``varimo train`` beyond the README's commands (``tests/test_readme.py`` trains every motion
type of the shared mocap with them and checks their levelling and the odd take left out):
``--keep-odd`` on the 09 runs (09_10 has no foot contacts: its levelling falls back to the
lowest foot points), the same take given twice, the flags' options, and ``varimo evaluate``
and ``varimo demo`` leaving out the odd take as ``train`` does.

Settings: ``--inducing 4 --stride 32 --max-iter 5`` keep the fits under 2 s per motion type;
the time left is reading and preparing the takes, which is what these tests are about.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import pytest

from tests.cli.helpers import check_levelled
from tests.conftest import mocap_path
from varimo.cli import main
from varimo.runtime.model import load

#: tiny fits, no calibration: these tests check what train reads, levels and
#: reports on every motion type (the calibrated default is measured in test_natural_motion)
SMALL = ["--inducing", "4", "--stride", "32", "--max-iter", "5", "--set", "calibrate=0"]


def _train(tmp_path: Path, takes: list[Path], *extra: str) -> tuple[dict, str, str]:
    """(model provenance, stdout, stderr) of ``varimo train TAKES -o model.npz SMALL EXTRA``."""
    out = tmp_path / "model.npz"
    so, se = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(so), contextlib.redirect_stderr(se):
        rc = main(["train", *map(str, takes), "-o", str(out), *SMALL, *extra])
    assert rc == 0, se.getvalue()
    return load(out).header["provenance"], so.getvalue(), se.getvalue()


@pytest.mark.mocap
def test_keep_odd_keeps_the_flagged_take():
    # what --keep-odd selects, without training twice (the runs' test trains with it)
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.screening import leave_out_odd
    from varimo.trainer.takes import load_takes

    takes = load_takes([mocap_path("cmu-daz-bvh", "07")])
    kept, _, left, _ = leave_out_odd(takes, (), TrainOptions(keep_odd=True), None)
    assert len(kept) == 12 and not left
    with pytest.warns(UserWarning, match=r"left out 1 of 12 takes .* 07_12 \(root ground"):
        kept, held, left, _ = leave_out_odd(takes[:-2], takes[-2:], TrainOptions(), None)
    # decided on training and held-out takes together: 07_12 was held out
    assert left == ["07_12"] and len(kept) == 10 and [m.name for m in held] == ["07_11"]


@pytest.mark.mocap
def test_the_same_take_given_twice_is_named(tmp_path):
    import dataclasses
    import warnings

    from varimo.trainer.screening import warn_duplicates
    from varimo.trainer.takes import load_takes

    takes = load_takes([mocap_path("cmu-daz-bvh", "07", f"07_0{i}.bvh") for i in (1, 2)])
    copy = dataclasses.replace(takes[0], name="walk_copy")
    with pytest.warns(UserWarning, match="walk_copy repeats 07_01"):
        warn_duplicates([*takes, copy])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # two different takes: no warning
        warn_duplicates(takes)


@pytest.mark.mocap
@pytest.mark.slow
def test_amc_takes_on_another_subjects_skeleton_are_named():
    import warnings

    from varimo.trainer.screening import warn_skeleton_fit
    from varimo.trainer.takes import load_takes

    amc = sorted(mocap_path("cmu-asfamc").glob("07_*.amc"))
    wrong = load_takes(amc, asf=mocap_path("hdm05", "HDM_bk.asf"))
    with pytest.warns(UserWarning, match=r"on HDM_bk.asf, the feet of 07_01, .* cm under"):
        warn_skeleton_fit(wrong)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # every shared AMC take on its own ASF fits
        warn_skeleton_fit(load_takes(amc))
        for amc in sorted(mocap_path("hdm05").glob("*/*.amc")):
            warn_skeleton_fit(load_takes([amc]))


def test_train_flags_reach_the_options():
    import argparse

    from varimo.commands import train as cmd

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["train", "x.bvh", "-o", "m.npz", "--keep-odd", "--no-level"])
    opts = cmd._options(args)
    assert opts.keep_odd and not opts.level
    opts = cmd._options(parser.parse_args(["train", "x.bvh", "-o", "m.npz"]))
    assert not opts.keep_odd and opts.level


@pytest.mark.mocap
@pytest.mark.slow
def test_runs_train_and_the_take_without_contacts_falls_back(tmp_path):
    """``varimo train ../shared/mocap/cmu-daz-bvh/09`` stopped with "only 0 foot-contact points
    found; cannot fit a floor" on 09_10 (its feet are never slower than 2 m/s within 15 cm of
    their lowest level).
    By default 09_10 is left out as odd (its feet lift 1.16 m against 0.37 m); with
    --keep-odd it trains and its levelling line says how its floor was placed."""
    prov, out, err = _train(tmp_path, [mocap_path("cmu-daz-bvh", "09")], "--keep-odd")
    assert "09_10" in prov["takes"] and prov["left_out"] == []
    assert "09_10: foot lift 1.16 m" in err  # still flagged, but kept
    check_levelled(prov, out, fallback=("09_10",))


@pytest.mark.mocap
def test_evaluate_leaves_out_the_odd_take(tmp_path):
    walks = [mocap_path("cmu-daz-bvh", "07", f"07_{i:02d}.bvh") for i in (1, 2, 3, 6, 12)]
    so = io.StringIO()
    with contextlib.redirect_stdout(so):
        rc = main(["evaluate", *map(str, walks), "--methods", "perlin", "--variants", "1",
                   "--seconds", "1", "--holdout", "1", "--stability-minutes", "0",
                   "--no-previews", "-o", str(tmp_path)])
    assert rc == 0
    assert "left out 1 take(s)" in so.getvalue() and "07_12 (" in so.getvalue()
    settings = json.loads((tmp_path / "run.json").read_text())["settings"]
    assert settings["left_out"] == ["07_12"]
    assert settings["heldout"] == ["07_06"] and "07_12" not in settings["takes"]


@pytest.mark.mocap
@pytest.mark.slow
def test_demo_training_leaves_out_the_odd_take(tmp_path):
    from dataclasses import replace

    from varimo import demo

    folder = tmp_path / "07"
    folder.mkdir()
    for t in ("07_01", "07_02", "07_03", "07_12"):  # links, not copies of the capture
        (folder / f"{t}.bvh").symlink_to(mocap_path("cmu-daz-bvh", "07", f"{t}.bvh"))
    logs: list[str] = []
    path = demo._train(folder, tmp_path, replace(demo.QUICK, takes=None), logs.append)
    assert load(path).header["provenance"]["left_out"] == ["07_12"]
    assert any("left out 1 of 4 takes" in s and "07_12" in s for s in logs)
    assert any("on 3 take(s)" in s for s in logs)
