"""varimo.integrations.tracks: frames with the ids of their rows become per-agent clips with
the frame each agent appears at; kept frames, order and gaps are checked. NumPy only (no
simulator needed); every value is exact (copies, no arithmetic)."""

from __future__ import annotations

import numpy as np
import pytest

from tests.exporters.helpers import synthetic_skeleton
from varimo.integrations.tracks import TrackRecorder
from varimo.runtime.crowd import Frame


def _frame(ids: list[int], index: int, j: int) -> Frame:
    """Rows whose values encode (agent id, frame index), so the clips can be checked."""
    n = len(ids)
    pos = np.array([[i, index, -i] for i in ids], dtype=float).reshape(n, 3)
    rot = np.zeros((n, j, 4))
    rot[..., 0] = 1.0
    rot[:, :, 1] = np.array(ids, dtype=float)[:, None] * 1e-3 + index * 1e-6
    return Frame(pos, np.tile([1.0, 0, 0, 0], (n, 1)), rot)


def test_agents_that_come_and_go_get_their_own_clips():
    skel = synthetic_skeleton()
    j = skel.n_joints
    rec = TrackRecorder(skel, 120.0, every=2)
    # agent 5 from frame 0 to 7, agent 2 from 3 to 9 (rows in a changing order), 9 from 8 on
    members = {k: [i for i, (a, b) in {5: (0, 7), 2: (3, 9), 9: (8, 11)}.items() if a <= k <= b]
               for k in range(12)}
    kept = []
    for k in range(12):
        ids = members[k][::-1] if k % 3 else members[k]
        kept.append(rec.add(k, ids, _frame(ids, k, j)))
    assert kept == [k % 2 == 0 for k in range(12)]
    t = rec.finish()
    assert t.fps == 60.0 and t.n_frames == 6
    assert t.ids.tolist() == [2, 5, 9]
    assert t.first.tolist() == [2, 0, 4]  # frames 4, 0 and 8 of 120 Hz are 2, 0, 4 of 60 Hz
    assert t.counts.tolist() == [3, 4, 2]
    for a, i in enumerate(t.ids):
        frames = 2 * (t.first[a] + np.arange(t.counts[a]))
        np.testing.assert_array_equal(t.root_translation[a][:, 1], frames)
        np.testing.assert_array_equal(t.root_translation[a][:, 0], i)
        np.testing.assert_array_equal(t.rotations[a][:, 0, 1], i * 1e-3 + frames * 1e-6)
    assert t.present(4).tolist() == [True, False, True]
    np.testing.assert_array_equal(t.offsets(), [[2, 0, -2], [5, 0, -5], [9, 0, -9]])
    m = t.motions()
    assert [x.name for x in m] == ["agent_2", "agent_5", "agent_9"] and m[0].fps == 60.0


def test_the_recorder_copies_frames():
    skel = synthetic_skeleton()
    rec = TrackRecorder(skel, 30.0)
    f = _frame([1], 0, skel.n_joints)
    rec.add(0, [1], f)
    f.root_positions[...] = 99.0  # the crowd reuses its buffers
    assert rec.finish().root_translation[0][0, 0] == 1.0


def test_gaps_order_and_shapes_are_refused():
    skel = synthetic_skeleton()
    j = skel.n_joints
    rec = TrackRecorder(skel, 30.0)
    for k, ids in enumerate([[1], [], [1]]):
        rec.add(k, ids, _frame(ids, k, j))
    with pytest.raises(ValueError, match="agent 1 is missing"):
        rec.finish()
    with pytest.raises(ValueError, match="increasing order"):
        rec.add(1, [1], _frame([1], 1, j))
    with pytest.raises(ValueError, match=r"2 ids needs root_positions \(2, 3\)"):
        rec.add(5, [1, 2], _frame([1], 5, j))
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="every"):
            TrackRecorder(skel, 30.0, every=bad)
    with pytest.raises(ValueError, match="fps"):
        TrackRecorder(skel, 0.0)
    empty = TrackRecorder(skel, 30.0).finish()
    assert empty.n_agents == 0 and empty.n_frames == 0
