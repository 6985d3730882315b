"""``varimo train`` on three CMU 07 walks (tiny settings), then ``varimo info MODEL`` and
``varimo sample`` writing BVHs that the BVH reader reads back on the model's skeleton.

The model is trained once per module (``--inducing 8 --stride 8 --max-iter 30``: a smoke
setting, not a good model); every test reads it.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.cli.helpers import assert_clear_error, varimo
from tests.conftest import mocap_path
from varimo.cli import main
from varimo.runtime.model_file import FORMAT_VERSION

TAKES = ("07_01.bvh", "07_02.bvh", "07_03.bvh")


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(model path, stdout of `varimo train`) for three walks, the last one held out."""
    paths = [str(mocap_path("cmu-daz-bvh", "07", t)) for t in TAKES]
    out = tmp_path_factory.mktemp("model") / "walk.npz"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["train", *paths, "-o", str(out), "--inducing", "8", "--stride", "8",
                   "--max-iter", "30", "--holdout", "1", "--seed", "3"])
    assert rc == 0
    return out, buf.getvalue()


def test_train_prints_takes_levelling_summary_and_writes_model(trained):
    path, out = trained
    assert path.is_file() and path.stat().st_size > 0
    assert "07_01: 312 frames at 120 fps, dropped 5 synthetic lead frame(s)" in out
    assert "held out (last 1 by name): 07_03" in out
    # one levelling line per training take (the held-out take is levelled but not reported)
    lev = out.split("levelling", 1)[1].split("summary", 1)[0]
    assert "07_01: floor tilt" in lev and "07_02: floor tilt" in lev and "07_03" not in lev
    table = out.split("summary", 1)[1].split("held DOFs", 1)[0].splitlines()
    header = next(i for i, s in enumerate(table) if s.startswith("joint"))
    rows = [s.split() for s in table[header + 1:] if s.strip()]
    assert rows and rows[0][0] == "hip"
    # the phase model's fits (case 0, one per unit) carry the held-out NLPD, a finite number
    steady = [r for r in rows if r[1] == "0"]
    assert len(steady) == len(rows) and all(np.isfinite(float(r[-1])) for r in steady)
    assert "held DOFs" in out and "leftEye (x y z)" in out  # eyes do not move in these takes
    assert f"wrote {path}" in out and "MB" in out


def test_info_model_reads_the_header(trained, capsys):
    path, _ = trained
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert f"format 'varimo.model' version {FORMAT_VERSION}" in out
    assert "43 joints" in out and "fps 120" in out
    assert "2 training takes: 07_01, 07_02" in out and "held out: 07_03" in out
    assert "n_inducing=8" in out and "stride=8" in out and "seed=3" in out
    assert "07_01: floor tilt" in out
    assert "held DOFs" in out
    # the per-fit table: every unit of the model appears, root first
    from varimo.runtime.model import load

    model = load(path)
    table = out.split("equation (2):", 1)[1]
    for u in model.units:
        assert f"  {u.name} " in table
    assert table.split("\n")[2].split()[0] == model.units[0].name


def test_sample_writes_bvhs_that_read_back(trained, tmp_path, capsys):
    from varimo.formats import read_bvh
    from varimo.runtime.model import load

    path, _ = trained
    out = tmp_path / "variants"
    assert main(["sample", str(path), "-n", "3", "--seconds", "0.5", "--seed", "1",
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    files = sorted(out.glob("*.bvh"))
    assert [f.name for f in files] == ["variant_000.bvh", "variant_001.bvh", "variant_002.bvh"]
    for f in files:
        assert f"wrote {f}" in printed
    model = load(path)
    back = [read_bvh(f) for f in files]
    for m in back:
        assert m.n_frames == 60 and m.fps == pytest.approx(120.0)
        assert m.skeleton.names == model.skeleton.names
        assert m.skeleton.same_as(model.skeleton) is None
        assert np.all(np.isfinite(m.rotations)) and np.all(np.isfinite(m.root_translation))
    # the variants differ from each other (a sampler that ignored its noise would not)
    a, b = back[0].positions(), back[1].positions()
    assert float(np.abs(a - b).max()) > 1e-3
    # the same seed gives the same files, byte for byte
    again = tmp_path / "again"
    assert main(["sample", str(path), "-n", "3", "--seconds", "0.5", "--seed", "1",
                 "-o", str(again)]) == 0
    for f in files:
        assert (again / f.name).read_bytes() == f.read_bytes()


def test_sample_crowd_formats(trained, tmp_path, capsys):
    pytest.importorskip("pxr")
    pytest.importorskip("pygltflib")
    path, _ = trained
    out = tmp_path / "crowd"
    assert main(["sample", str(path), "-n", "2", "--seconds", "0.25", "-o", str(out),
                 "--format", "usda,glb", "--crowd"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["crowd.glb", "crowd.usda", "variant_000.bvh", "variant_001.bvh"]
    text = (out / "crowd.usda").read_text()
    assert text.count("def SkelAnimation") == 2 or text.count("SkelAnimation") >= 2


def test_train_and_sample_errors_are_one_line(trained, tmp_path):
    path, _ = trained
    take = mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    assert_clear_error(varimo("train", take, "-o", tmp_path / "m.npz"), "at least two")
    assert_clear_error(varimo("train", take, take, "-o", tmp_path / "m.txt"), ".npz")
    assert_clear_error(varimo("train", tmp_path / "none", "-o", tmp_path / "m.npz"),
                       "no such take")
    other = mocap_path("cmu-3dsmax-bvh", "131_01.bvh")
    assert_clear_error(varimo("train", take, other, "-o", tmp_path / "m.npz"), "131_01",
                       "skeleton differs")
    assert_clear_error(varimo("sample", path, "-o", tmp_path / "v", "--format", "fbx"), "fbx")
    assert_clear_error(varimo("sample", path, "-o", tmp_path / "v", "-n", "0"), "-n")
    assert_clear_error(varimo("sample", path, "-o", tmp_path / "v", "--crowd"), "--crowd")
    broken = tmp_path / "broken.npz"
    broken.write_bytes(path.read_bytes()[:4000])
    assert_clear_error(varimo("sample", broken, "-o", tmp_path / "v"), str(broken))


def test_set_takes_each_option_as_its_own_type():
    """``--set KEY=VALUE`` parses by the TrainOptions field's annotation: an optional int
    (augment_copies) used to be read as a float, and training then failed deep inside."""
    import argparse

    from varimo.commands import train as cmd
    from varimo.runtime.errors import VarimoError

    args = argparse.Namespace(fps=None, inducing=None, stride=None, restarts=None,
                              max_iter=None, seed=None, independent=False, holdout=0,
                              no_root_context=False, context=None,
                              set=["augment_copies=2", "augment_alpha=0.2", "smooth_s=0.05",
                                   "level=false", "fps=none"])
    opts = cmd._options(args)
    assert opts.augment_copies == 2 and isinstance(opts.augment_copies, int)
    assert opts.augment_alpha == 0.2 and opts.smooth_s == 0.05
    assert opts.level is False and opts.fps is None
    for bad, want in (("augment_copies=two", "expected a int or none"),
                      ("augment_tau_s=none", "expected a float"),
                      ("n_inducing=2.5", "expected a int"), ("level=maybe", "bool"),
                      ("nonsense=1", "KEY one of")):
        args.set = [bad]
        with pytest.raises(VarimoError, match=want):
            cmd._options(args)
