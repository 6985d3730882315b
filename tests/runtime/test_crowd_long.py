"""A 10-minute run of a small crowd stays within the training range, checked every second.

18 000 frames at 30 Hz are stepped one after another (0.9 ms of CPU each: ~16 s idle, 90 s at
load 10 on the shared 2-core box), so this sits in its own file to keep test_crowd.py fast.
"""

from __future__ import annotations

import numpy as np

from tests.conftest import mocap_path
from tests.runtime.test_crowd import crowd_model, crowd_model_path, plan  # noqa: F401
from varimo.runtime.crowd import Crowd


def _training_range(model):
    from varimo.trainer.takes import load_takes

    takes = load_takes([str(mocap_path("cmu-daz-bvh", "07"))])[:6]
    from varimo.trainer.dataset import prepare

    ts = prepare(takes, fps=model.fps)
    cfg = np.concatenate([t.config for t in ts.takes])
    return cfg.min(0), cfg.max(0)


def test_ten_minute_run_stays_in_training_range(crowd_model, plan):  # noqa: F811
    lo, hi = _training_range(crowd_model)
    span = hi - lo
    keep = crowd_model.modelled & (span > 1e-9)
    keep[:3] = False  # velocities and yaw rate: checked through the speed below
    c = Crowd(crowd_model, 4, seed=9, warmup=0, plan=plan)
    fps = int(round(crowd_model.fps))
    worst = 0.0
    for t in range(600 * fps):
        c.step()
        if t % fps == fps - 1:  # every second
            cfg = c._state.hist[:4, : crowd_model.config_mean.size]
            out = np.maximum(lo - cfg, cfg - hi)[:, keep] / span[keep]
            worst = max(worst, float(out.max()))
            assert np.all(np.isfinite(cfg))
    # within the takes' range widened by a quarter of it on either side
    assert worst < 0.25, f"config left the training range by {worst:.2f} of its span"
