"""Issue 17: every file varimo writes is complete or absent (``runtime/atomic.py``).

Each writer is run twice over an existing file: once normally (the new file replaces the old,
no temporary file stays), once with the last step before the rename failing (the old file is
untouched and the temporary file is removed). The SIGKILL test of whole commands is
``tests/cli/test_sigkill.py``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from varimo.runtime import atomic
from varimo.runtime.model import load

SAMPLE = Path(__file__).resolve().parents[1] / "samples" / "cmu07_walk.npz"
OLD = b"the old, complete file"


@pytest.fixture(scope="module")
def motion():
    return load(SAMPLE).sample(1, 4, seed=1).motions()[0]


def _write_model(path: Path, motion) -> None:
    from varimo.runtime.model_file import write_model_file

    write_model_file(path, {"what": "test"}, {"a": np.arange(3.0)})


def _write_bvh(path: Path, motion) -> None:
    from varimo.formats import write_bvh

    write_bvh(motion, path)


def _write_usd(path: Path, motion) -> None:
    pytest.importorskip("pxr")
    from varimo.exporters.usd import write_usd

    write_usd(motion, path)


def _write_gltf(path: Path, motion) -> None:
    pytest.importorskip("pygltflib")
    from varimo.exporters.gltf import write_gltf

    write_gltf(motion, path)


def _write_png(path: Path, motion) -> None:
    pytest.importorskip("imageio")
    from varimo.exporters.preview import save_png

    save_png(np.zeros((8, 8, 3), dtype=np.uint8), path)


def _write_gif(path: Path, motion) -> None:
    pytest.importorskip("imageio")
    from varimo.exporters import preview

    preview.save_animation(path, motion, seconds=0.08)


def _write_json(path: Path, motion) -> None:
    atomic.write_text(path, '{"files": []}')


def _write_metrics(path: Path, motion) -> None:
    pytest.importorskip("scipy")
    from varimo.trainer.evaluate.report_writer import write_metrics_json

    write_metrics_json(path, {"model": {"dtw": 1.0}})


def _write_report(path: Path, motion) -> None:
    pytest.importorskip("scipy")
    from varimo.trainer.evaluate.report_writer import MarkdownReport

    MarkdownReport("test").text("evaluation").write(path)


def _write_figure(path: Path, motion) -> None:
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from varimo.trainer.evaluate.figure import save_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1])
    save_figure(fig, path)


WRITERS = {"model.npz": _write_model, "clip.bvh": _write_bvh, "clip.usda": _write_usd,
           "clip.usdc": _write_usd, "clip.glb": _write_gltf, "clip.gltf": _write_gltf,
           "sheet.png": _write_png, "walk.gif": _write_gif, "library.json": _write_json,
           "metrics.json": _write_metrics, "report.md": _write_report, "bars.png": _write_figure}


@pytest.fixture
def no_render(monkeypatch):
    pytest.importorskip("imageio")
    from varimo.exporters import preview

    # the rendering is not what is tested (it needs OpenGL): blank frames stand in for it
    monkeypatch.setattr(preview, "render_frames",
                        lambda *a, **k: [np.zeros((8, 8, 3), np.uint8)] * 2)


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_writer_replaces_the_old_file_whole(name, tmp_path, motion, no_render):
    path = tmp_path / name
    path.write_bytes(OLD)
    WRITERS[name](path, motion)
    assert path.read_bytes() != OLD and path.stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]  # no temporary file left


@pytest.mark.parametrize("name", sorted(WRITERS))
def test_failed_writer_keeps_the_old_file(name, tmp_path, motion, no_render, monkeypatch):
    path = tmp_path / name
    path.write_bytes(OLD)

    def disk_full(fd: int) -> None:
        raise OSError("disk full (simulated)")

    # fails after the writer has written the whole temporary file, just before the rename
    monkeypatch.setattr(atomic.os, "fsync", disk_full)
    with pytest.raises(OSError, match="simulated"):
        WRITERS[name](path, motion)
    assert path.read_bytes() == OLD
    assert sorted(p.name for p in tmp_path.iterdir()) == [name]


def test_usd_reloads_a_stage_open_on_the_target(tmp_path, motion):
    pxr = pytest.importorskip("pxr")
    from varimo.exporters.usd import write_usd

    path = tmp_path / "clip.usda"
    write_usd(motion, path)
    stage = pxr.Usd.Stage.Open(str(path))
    longer = load(SAMPLE).sample(1, 9, seed=1).motions()[0]
    write_usd(longer, path)
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() == 8  # the new layer, not cached


def test_temporary_name_is_beside_the_target_and_matches_the_glob(tmp_path):
    tmp = atomic.temp_path(tmp_path / "crowd.usda")
    assert tmp.parent == tmp_path and tmp.suffix == ".usda"
    assert str(os.getpid()) in tmp.name
    assert tmp.name.startswith(".") and tmp.match(atomic.TEMP_GLOB)


def test_exception_inside_replacing_removes_the_temporary_file(tmp_path):
    path = tmp_path / "out.txt"
    with pytest.raises(KeyError), atomic.replacing(path) as tmp:
        tmp.write_text("half")
        raise KeyError("writer failed")
    assert list(tmp_path.iterdir()) == []


def test_writer_that_writes_nothing_is_an_error(tmp_path):
    path = tmp_path / "out.txt"
    path.write_bytes(OLD)
    with pytest.raises(OSError, match="wrote nothing"), atomic.replacing(path):
        pass
    assert path.read_bytes() == OLD
