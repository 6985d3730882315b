"""``varimo demo``: the quick mode end to end (train on three walks, sample, export, preview),
the bundled-model fallback, and the clear error when neither data nor model is there."""

from __future__ import annotations

import numpy as np
import pytest

from tests.cli.helpers import assert_clear_error
from tests.conftest import MOCAP, mocap_path
from varimo import demo
from varimo.cli import main


def _preview_works() -> bool:
    try:
        from varimo.exporters.render import gl_platform

        gl_platform()
        return True
    except Exception:  # no pyrender or no GL: the demo skips the preview with a note
        return False


def _check_outputs(res, n_variants: int) -> None:
    from varimo.formats import read_bvh

    bvhs = sorted((res.out / "bvh").glob("*.bvh"))
    assert len(bvhs) == n_variants
    m = read_bvh(bvhs[0])
    assert m.n_frames >= 2 and np.all(np.isfinite(m.root_translation))
    written = {p.name for p, _ in res.files}
    for name in ("model.npz", "variants.usd", "variants.glb"):
        assert name in written, (name, written, res.notes)
        assert (res.out / name).stat().st_size > 0
    if _preview_works():
        png = res.out / "preview.png"
        assert "preview.png" in written, res.notes
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    else:
        assert any("preview" in n for n in res.notes)


@pytest.mark.slow
def test_demo_quick_trains_samples_exports_previews(tmp_path, monkeypatch, capsys):
    mocap_path("cmu-daz-bvh", "07", "07_01.bvh")
    monkeypatch.setenv("VARIMO_MOCAP", str(MOCAP))
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "training on 3 take(s)" in printed
    assert f"everything is in {out}" in printed
    res = demo.DemoResult(out=out, model_path=out / "model.npz", trained=True,
                          files=[(p, "") for p in out.rglob("*") if p.is_file()])
    _check_outputs(res, demo.QUICK.variants)
    for p in out.rglob("*.*"):
        assert str(p) in printed  # the demo says where everything is


def test_demo_falls_back_to_the_bundled_model(tmp_path, monkeypatch, tiny_model):
    """Without the walks the demo copies the bundled model and goes on from there (the
    session's tiny model, tests/conftest.py, stands in for samples/cmu07_walk.npz)."""
    import shutil

    bundled = tmp_path / "samples" / demo.BUNDLED_NAME
    bundled.parent.mkdir()
    shutil.copyfile(tiny_model(), bundled)
    monkeypatch.setattr(demo, "find_walks", lambda cwd=None: None)
    monkeypatch.setattr(demo, "bundled_candidates", lambda cwd=None: [bundled])
    logs: list[str] = []
    res = demo.run_demo(tmp_path / "out", quick=True, log=logs.append)
    assert not res.trained
    assert any("bundled model" in s and "looked in" in s for s in logs)  # says where
    assert (res.out / "model.npz").read_bytes() == bundled.read_bytes()
    _check_outputs(res, demo.QUICK.variants)


def test_demo_without_data_or_model_says_what_it_looked_for(tmp_path):
    """Run from a folder with neither the walks nor the bundled model: one clear line."""
    empty = tmp_path / "nothing"
    empty.mkdir()
    src = tmp_path / "src"
    src.mkdir()
    import os
    import subprocess
    import sys

    env = dict(os.environ, VARIMO_MOCAP=str(empty))
    # the source tree's own ../shared and samples/ may exist; this test is about the message,
    # so it runs the logic with the source-relative candidates switched off
    code = ("import sys, varimo.demo as d; from pathlib import Path; "
            f"d.SOURCE_ROOT = Path({str(empty)!r}); "
            "from varimo.cli import main; sys.exit(main(['demo', '--quick', '-o', "
            f"{str(tmp_path / 'o')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=src,
                       env=env, timeout=120)
    line = assert_clear_error(r, "found neither", "VARIMO_MOCAP", demo.BUNDLED_NAME)
    assert str(empty) in line
