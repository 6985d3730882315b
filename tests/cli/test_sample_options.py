"""``varimo sample --fps`` and ``varimo bake``'s formats on the bundled model; one default seed
for every command that samples (issue 16)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from varimo import cli
from varimo.formats import read_bvh

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"


def test_sample_at_another_frame_rate_keeps_the_length(tmp_path, capsys):
    assert cli.main(["sample", str(SAMPLE), "-n", "1", "--seconds", "1.5", "--fps", "30",
                     "-o", str(tmp_path)]) == 0
    m = read_bvh(tmp_path / "variant_000.bvh")
    # --seconds counts frames the same way at any rate: 1.5 s at 30 fps is 45 frames
    assert m.fps == pytest.approx(30.0, rel=1e-6) and m.n_frames == 45
    assert "written at 30 fps" in capsys.readouterr().out
    assert cli.main(["sample", str(SAMPLE), "-o", str(tmp_path), "--fps", "0"]) == 2


def test_bake_writes_every_format_sample_writes(tmp_path, capsys):
    out = tmp_path / "lib"
    assert cli.main(["bake", str(SAMPLE), "--agents", "2", "--seconds", "0.25", "-o", str(out),
                     "--format", "usda,gltf"]) == 0
    info = json.loads((out / "library.json").read_text())
    assert info["files"] == ["crowd_000.usda", "crowd_000.gltf"]  # one shard
    assert (out / "crowd_000.usda").read_text().startswith("#usda")


def test_every_sampling_command_has_the_same_default_seed():
    parser = cli.build_parser()
    seeds = {}
    for name in ("sample", "bake", "preview"):
        sub = cli._subparser(parser, name)
        seeds[name] = next(a.default for a in sub._actions if "--seed" in a.option_strings)
    assert set(seeds.values()) == {0}, seeds


def test_bake_loop_writes_clips_near_the_asked_length(tmp_path, capsys):
    out = tmp_path / "loops"
    assert cli.main(["bake", str(SAMPLE), "--agents", "2", "--seconds", "2", "--loop",
                     "--format", "bvh", "-o", str(out)]) == 0
    info = json.loads((out / "library.json").read_text())
    assert [c["variant"] for c in info["loops"]] == ["variant_000", "variant_001"]
    for c in info["loops"]:
        m = read_bvh(out / f"{c['variant']}.bvh")
        assert m.n_frames == c["frames"] == c["stop"] - c["start"]
        assert 0.85 * 240 <= m.n_frames <= 1.15 * 240


def test_sampling_in_batches_for_the_progress_bar_gives_the_same_variants():
    from varimo.commands.sample import CHUNK, sample_motions
    from varimo.runtime import load

    model = load(SAMPLE)
    n = CHUNK + 3  # two batches, the second partial
    got = sample_motions(model, n, 40, 3, 1.0)
    ref = model.sample(n, 40, seed=3).motions()
    assert [m.name for m in got] == [m.name for m in ref]
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a.rotations, b.rotations)
        np.testing.assert_array_equal(a.root_translation, b.root_translation)


@pytest.mark.parametrize("feet", ["plant", "clean"])
def test_sampling_reports_every_frame_to_the_bar(monkeypatch, feet):
    # the bar of `varimo sample` moves per frame: a batch of 100 variants is one model call
    from varimo.commands import sample as cmd
    from varimo.runtime import load

    steps = []

    class Bar:
        def __init__(self, total, desc, unit):
            self.total = total

        def __enter__(self):
            return steps.append

        def __exit__(self, *exc):
            return False

    monkeypatch.setattr("varimo.progress.progress", Bar)
    motions = cmd.sample_motions(load(SAMPLE), 3, 40, 0, 1.0, feet=feet)
    assert len(motions) == 3 and steps == [3] * 40
