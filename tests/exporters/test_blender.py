"""Blender imports what we write (headless): armature bone counts and action frame ranges.

Two ways to run Blender, each used when present (the tests skip with the reason otherwise):
- the ``blender`` executable (Debian's package ``blender``): glTF; USD too if that build has it
  (Debian's 3.4 does not);
- a Python with PyPI's ``bpy`` (``$VARIMO_BPY_PYTHON``, default ``/opt/bpy-venv/bin/python``, a
  venv with ``pip install "numpy<2" bpy``): glTF and USD.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.exporters.helpers import real_bvh_take, synthetic_motion

# Runs inside Blender: import each file given after "--" into an empty scene at the take's fps,
# print one JSON line per file.
_SCRIPT = r'''
import json, sys
import numpy
if not hasattr(numpy, "bool"):  # Debian's Blender 3.4 glTF add-on still uses numpy.bool
    numpy.bool = bool
import bpy
args = sys.argv[sys.argv.index("--") + 1:]
for spec in args:
    path, fps = spec.rsplit("@", 1)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.render.fps = int(float(fps))
    if path.endswith((".glb", ".gltf")):
        bpy.ops.import_scene.gltf(filepath=path)
    elif not bpy.app.build_options.usd:
        print("BLENDER " + json.dumps({"path": path, "skip": "this Blender has no USD"}))
        continue
    else:
        bpy.ops.wm.usd_import(filepath=path)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    heads = {}
    if len(arms) == 1:  # world bone heads (= joint positions) at frame 10
        bpy.context.scene.frame_set(10)
        bpy.context.view_layer.update()
        a = arms[0]
        heads = {b.name: list(a.matrix_world @ b.head) for b in a.pose.bones}
    print("BLENDER " + json.dumps({
        "path": path, "version": bpy.app.version_string,
        "bones": sorted(len(a.data.bones) for a in arms),
        "actions": [list(a.frame_range) for a in bpy.data.actions], "heads": heads,
        "meshes": sum(o.type == "MESH" and o.find_armature() is not None
                      for o in bpy.data.objects)}))
'''


def _runners() -> list[tuple[str, list[str]]]:
    out = []
    exe = shutil.which("blender")
    if exe:
        out.append(("blender", [exe, "-b", "--factory-startup", "--python-exit-code", "1",
                                "--python"]))
    py = os.environ.get("VARIMO_BPY_PYTHON", "/opt/bpy-venv/bin/python")
    if Path(py).exists():
        out.append(("bpy", [py]))
    return out


RUNNERS = _runners()


def _run(cmd: list[str], script: Path, files: list[tuple[Path, float]]) -> dict[str, dict]:
    args = [f"{p}@{fps}" for p, fps in files]
    r = subprocess.run(cmd + [str(script), "--"] + args, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    res = {}
    for line in r.stdout.splitlines():
        if line.startswith("BLENDER "):
            d = json.loads(line[len("BLENDER "):])
            res[d["path"]] = d
    assert len(res) == len(files), r.stdout[-2000:] + r.stderr[-2000:]
    return res


@pytest.mark.skipif(not RUNNERS, reason="no Blender: neither the `blender` executable "
                    "(apt-get install blender) nor a Python with bpy ($VARIMO_BPY_PYTHON)")
@pytest.mark.parametrize("runner", [r[0] for r in RUNNERS] or ["none"])
def test_blender_imports_armature_and_action(tmp_path, runner):
    from varimo.exporters.gltf import write_gltf

    cmd = dict(RUNNERS)[runner]
    real = real_bvh_take().slice(0, 90)  # 43 joints at 120 fps; a slice keeps Blender quick
    crowd = [synthetic_motion(seed=s, n_frames=n) for s, n in ((0, 40), (1, 30))]
    files: list[tuple[Path, float]] = [
        (write_gltf(real, tmp_path / "real.glb"), real.fps),
        (write_gltf(crowd, tmp_path / "crowd.gltf"), 30.0),
    ]
    try:
        from varimo.exporters.usd import write_usd

        files += [(write_usd(real, tmp_path / "real.usdc"), real.fps),
                  (write_usd(crowd, tmp_path / "crowd.usda"), 30.0)]
    except ImportError:
        pass
    script = tmp_path / "import_in_blender.py"
    script.write_text(_SCRIPT)
    res = _run(cmd, script, files)
    j_real, j_syn = real.skeleton.n_joints, crowd[0].skeleton.n_joints
    checked = 0
    for path, _ in files:
        d = res[str(path)]
        if "skip" in d:
            continue
        checked += 1
        is_real = path.stem == "real"
        want_bones = [j_real] if is_real else [j_syn, j_syn]
        assert d["bones"] == want_bones, d
        assert d["meshes"] == len(want_bones), d  # each skinned body bound to an armature
        want_end = (real.n_frames if is_real else 40) - 1
        assert d["actions"], d
        starts = [a[0] for a in d["actions"]]
        ends = [a[1] for a in d["actions"]]
        assert min(starts) == pytest.approx(0.0, abs=1e-3), d
        assert max(ends) == pytest.approx(want_end, abs=1e-3), d
        if is_real:  # Blender's posed bone heads at frame 10 are our FK joints (Blender is z-up:
            # its (x, y, z) is our (x, -z, y)); float32 inside Blender, so 1e-4 of the height
            fk = real.positions()[10]
            want = {n: (p[0], -p[2], p[1]) for n, p in zip(real.skeleton.names, fk, strict=True)}
            heads = d["heads"]
            assert set(heads) == set(want), sorted(set(heads) ^ set(want))[:5]
            err = max(max(abs(a - b) for a, b in zip(heads[n], want[n], strict=True))
                      for n in want)
            assert err < 1e-4 * real.skeleton.height(), err
    assert checked >= 2  # at least the two glTF files
