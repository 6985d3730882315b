"""Baking a library in shards (issue 14, ``varimo.library``): the same variants whatever the
shard size and scheduler; a worker killed mid-bake, or the whole bake interrupted and rerun,
still gives the complete library, no shard truncated or duplicated, finished shards not
redone; a bake with other settings replaces the library."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from varimo import cli
from varimo.cluster import open_pool
from varimo.formats.clips_npz import read_clips
from varimo.library import JOURNAL, MANIFEST, BakeSpec, bake_library, file_digest
from varimo.runtime.atomic import TEMP_GLOB
from varimo.runtime.model import load

pytestmark = pytest.mark.mocap  # the tiny model is trained on two CMU walks


def _spec(model: Path, agents: int, shard: int, seed: int = 0, **kw) -> BakeSpec:
    m = load(model)
    return BakeSpec(model=str(model), model_sha256=file_digest(model), agents=agents,
                    frames=int(m.fps * 0.5), seed=seed, formats=("bvh", "npz"),
                    shard_size=shard, **kw)


def _files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.name != MANIFEST}


def _clips(out: Path) -> np.ndarray:
    parts = sorted(out.glob("crowd_*.npz"))
    return np.concatenate([read_clips(p).rotations for p in parts])


def _check_library(out: Path, spec: BakeSpec) -> dict:
    info = json.loads((out / MANIFEST).read_text())
    assert info["complete"] and [s["shard"] for s in info["shards"]] == list(
        range(len(spec.shards())))  # every shard once
    names = [f["name"] for s in info["shards"] for f in s["files"]]
    assert len(names) == len(set(names))
    assert sorted(names) == sorted(_files(out))  # nothing else in the folder, no temporaries
    for s in info["shards"]:
        for f in s["files"]:
            assert file_digest(out / f["name"]) == f["sha256"]  # none truncated
    return info


def test_the_same_variants_whatever_the_sharding_and_scheduler(tiny_model, dask_cluster,
                                                               tmp_path):
    model = tiny_model()
    a, b = tmp_path / "a", tmp_path / "b"
    with open_pool("none") as pool:
        bake_library(_spec(model, 7, 4), a, pool, 120.0)
    with open_pool(dask_cluster[0], quiet=True) as pool:
        bake_library(_spec(model, 7, 2), b, pool, 120.0)
    _check_library(a, _spec(model, 7, 4))
    _check_library(b, _spec(model, 7, 2))
    fa, fb = _files(a), _files(b)
    bvh = [n for n in fa if n.endswith(".bvh")]
    assert len(bvh) == 7 and all(fa[n] == fb[n] for n in bvh)
    np.testing.assert_array_equal(_clips(a), _clips(b))  # the crowd files hold them too
    assert read_clips(b / "crowd_002.npz").first == 4


def _kill_one_worker(client) -> int:
    pids = client.run(os.getpid)
    victim = sorted(pids.values())[0]
    os.kill(victim, signal.SIGKILL)
    return victim


def test_a_worker_killed_mid_bake_still_completes(tiny_model, dask_cluster, tmp_path):
    model = tiny_model()
    address, client = dask_cluster
    ref = tmp_path / "ref"
    with open_pool("none") as pool:
        bake_library(_spec(model, 12, 1), ref, pool, 120.0)
    out = tmp_path / "lib"
    killed = []

    def after_shard(_count: int) -> None:
        if not killed:  # after the first shard, while the others are queued or running
            killed.append(_kill_one_worker(client))

    with open_pool(address, quiet=True) as pool:
        baked, skipped = bake_library(_spec(model, 12, 1), out, pool, 120.0, after_shard)
    assert killed and (baked, skipped) == (12, 0)
    _check_library(out, _spec(model, 12, 1))
    assert _files(out) == _files(ref)
    client.wait_for_workers(2, timeout=60)  # the nanny restarted it for the next tests


def test_a_temporary_left_mid_bake_by_a_killed_writer_is_removed(tiny_model, tmp_path):
    # what the killed worker above leaves when the kill lands inside a write; here placed
    # deterministically after the first shard, under the name pattern a writer uses
    model = tiny_model()
    out = tmp_path / "lib"
    left = out / ".variant_001.bvh.tmp-99999.bvh"

    def after_shard(_count: int) -> None:
        left.write_bytes(b"HIERARCHY\n")

    with open_pool("none") as pool:
        bake_library(_spec(model, 3, 1), out, pool, 120.0, after_shard)
    assert not left.exists()
    _check_library(out, _spec(model, 3, 1))


def test_an_interrupted_bake_rerun_keeps_the_finished_shards(tiny_model, tmp_path):
    model = tiny_model()
    out = tmp_path / "lib"
    args = ["bake", str(model), "--agents", "8", "--seconds", "0.5", "-o", str(out),
            "--format", "bvh,npz", "--shard-size", "1", "--scheduler", "none"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    p = subprocess.Popen([sys.executable, "-m", "varimo", *args], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = out / JOURNAL  # one line of settings, then one per finished shard
    deadline = time.monotonic() + 120  # a hang guard, not a timing
    while time.monotonic() < deadline and p.poll() is None:
        try:
            if len(journal.read_text().splitlines()) >= 3:
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    p.send_signal(signal.SIGKILL)
    p.wait()
    if not journal.exists():
        pytest.skip("the bake finished before it could be killed")
    kept = [json.loads(line) for line in journal.read_text().splitlines()[1:]
            if line.endswith("}")]
    assert len(kept) >= 2
    stamps = {f["name"]: (out / f["name"]).stat().st_mtime_ns for s in kept
              for f in s["files"]}
    assert cli.main(args) == 0
    spec = BakeSpec(model=str(Path(model).resolve()), model_sha256=file_digest(model),
                    agents=8, frames=60, formats=("bvh", "npz"), shard_size=1)
    _check_library(out, spec)
    for name, stamp in stamps.items():  # finished shards were not redone
        assert (out / name).stat().st_mtime_ns == stamp
    assert not list(out.glob(TEMP_GLOB))
    fresh = tmp_path / "fresh"
    assert cli.main([*args[:7], str(fresh), *args[8:]]) == 0
    assert _files(fresh) == _files(out)


def test_a_bake_with_other_settings_replaces_the_library(tiny_model, tmp_path, capsys):
    model = tiny_model()
    out = tmp_path / "lib"
    base = ["bake", str(model), "--seconds", "0.25", "-o", str(out), "--format", "bvh,npz",
            "--scheduler", "none"]
    assert cli.main([*base, "--agents", "5", "--shard-size", "2"]) == 0
    assert cli.main([*base, "--agents", "2", "--seed", "3"]) == 0
    assert "replacing the library" in capsys.readouterr().err
    info = json.loads((out / MANIFEST).read_text())
    assert info["seed"] == 3 and "stale" not in info
    assert sorted(_files(out)) == ["crowd_000.npz", "variant_000.bvh", "variant_001.bvh"]
