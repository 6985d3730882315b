"""samples/jupedsim_bottleneck.py runs as the README and samples/README.md show it, small.

Six agents for six simulated seconds: every output is written (the USD and glb crowd files,
the top-down plot, the rendered frame), the crowd files hold one animated skeleton per agent,
and the frame shows figures (not an empty floor). The big run's figures are in
docs/results.md.
"""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("jupedsim", reason="JuPedSim is not installed (pip install 'varimo[sim]')")
pytest.importorskip("pyrender", reason="previews need pyrender (pip install 'varimo[preview]')")
pytest.importorskip("pxr", reason="USD needs usd-core (pip install 'varimo[export]')")

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "jupedsim_bottleneck.py"


def test_the_sample_writes_its_crowd_files_plot_and_frame(tmp_path, capsys):
    from pxr import Usd, UsdSkel

    main = runpy.run_path(str(SAMPLE))["main"]
    out = tmp_path / "bottleneck"
    assert main(["--agents", "6", "--seconds", "6", "--every", "12", "--frame-at", "3",
                 "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "6 agents" in printed
    for name in ("bottleneck.usdc", "bottleneck.glb", "bottleneck.png", "bottleneck_frame.png"):
        assert (out / name).stat().st_size > 0, name
    stage = Usd.Stage.Open(str(out / "bottleneck.usdc"))
    anims = [p for p in stage.Traverse() if p.IsA(UsdSkel.Animation)]
    assert len(anims) == 6
    import imageio.v3 as iio

    frame = iio.imread(out / "bottleneck_frame.png")[..., :3].astype(float)
    # the floor is a grey checkerboard: figures are the saturated pixels
    saturation = frame.max(-1) - frame.min(-1)
    assert np.mean(saturation > 60) > 0.005
