"""A 10-minute run of a small crowd stays within the training range, checked every second, and
the frames it shows (planted feet) stay finite and above the floor.

18 000 frames at 30 Hz are stepped one after another (0.9 ms of CPU each: ~16 s idle, 90 s at
load 10 on the shared 2-core box), so this sits in its own file to keep test_crowd.py fast.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.runtime.crowd import Crowd
from varimo.runtime.kinematics import forward_kinematics


def _training_range(model):
    from varimo.trainer.takes import load_takes

    takes = load_takes([str(mocap_path("cmu-daz-bvh", "07"))])[:6]
    from varimo.trainer.dataset import prepare

    ts = prepare(takes, fps=model.fps)
    cfg = np.concatenate([t.config for t in ts.takes])
    return cfg.min(0), cfg.max(0)


@pytest.mark.slow
def test_ten_minute_run_stays_in_training_range(crowd_model, plan):
    """Every second of 10 minutes, for 4 agents: every modelled DOF within the takes' range
    widened by its span on either side (a drift or blow-up leaves that), 99 % of the DOF
    samples within the range widened by a tenth of it (the small model's foot and hand twists
    overshoot briefly: measured at most 0.5 of the span, in 13 of 600 seconds), and the root
    height and ground speed those of a walk."""
    lo, hi = _training_range(crowd_model)
    span = hi - lo
    keep = crowd_model.modelled & (span > 1e-9)
    keep[:3] = False  # velocities and yaw rate: checked through the speed below
    c = Crowd(crowd_model, 4, seed=9, warmup=0, plan=plan)  # planted feet, the default
    fps = int(round(crowd_model.fps))
    out, height, speed = [], [], []
    rest = np.asarray(crowd_model.foot_rest_height)  # per foot joint
    for t in range(600 * fps):
        f = c.step()
        if t % fps == fps - 1:  # every second
            cfg = plan.configs(c._state.take(slice(0, 4)))
            assert np.all(np.isfinite(cfg))
            # what the crowd shows: finite unit quaternions, feet never below the floor
            assert np.all(np.isfinite(f.rotations)) and np.all(np.isfinite(f.root_positions))
            np.testing.assert_allclose(np.linalg.norm(f.rotations, axis=-1), 1.0, atol=1e-9)
            pos, _ = forward_kinematics(crowd_model.skeleton, f.rotations, f.root_positions)
            assert np.all(pos[:, list(crowd_model.feet), 1] >= rest - 1e-9)
            out.append(np.maximum(lo - cfg, cfg - hi)[:, keep] / span[keep])
            height.append(cfg[:, 3])
            speed.append(np.hypot(cfg[:, 0], cfg[:, 1]))
    out = np.array(out)
    assert out.max() < 1.0, f"a DOF left the training range by {out.max():.2f} of its span"
    assert np.mean(out > 0.1) < 0.01, f"{100 * np.mean(out > 0.1):.1f} % of samples outside"
    height, speed = np.array(height), np.array(speed)
    assert np.all((height > lo[3] - 0.05) & (height < hi[3] + 0.05)), (height.min(), height.max())
    assert np.all((speed > 0.3) & (speed < 2.5)), (speed.min(), speed.max())
