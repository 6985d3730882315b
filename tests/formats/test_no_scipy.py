"""``varimo.formats`` needs NumPy, the standard library and ``varimo.runtime`` only.

- Statically: every import in every module under ``formats/`` (top level or inside functions)
  is NumPy, the standard library, ``varimo.runtime`` or the package itself.
- Dynamically: in a subprocess where SciPy, the trainer and the exporters cannot be imported,
  ``import varimo.formats``, read a BVH and an ASF/AMC take (small hand-written files, and the
  shared real takes when they are there) and write BVH in centimetres and in CMU ASF units; the
  trainer is never imported.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO, mocap_path
from tests.formats.samples import SMALL, TINY_AMC, TINY_ASF

FORMATS = REPO / "formats"
BLOCKED = ("scipy", "tqdm", "threadpoolctl", "sklearn", "pxr", "pygltflib", "trimesh",
           "pyrender", "matplotlib", "imageio", "varimo.trainer", "varimo.exporters",
           "varimo.commands")
#: may be imported by formats/: besides these, the standard library and relative imports
ALLOWED = ("numpy", "varimo.runtime", "varimo.formats", "__future__")

#: prepended to the child's code: a None in sys.modules makes importing that name (or anything
#: below it) raise ImportError
BLOCKER = f"import sys\nsys.modules.update(dict.fromkeys({BLOCKED!r}))\n"

#: the child: read argv[1] (BVH) and argv[2]/argv[3] (AMC, ASF), write and re-read BVH
CHILD = """
import sys
from pathlib import Path
import numpy as np
import varimo.formats as vf
bvh, amc, asf, out = sys.argv[1:5]
unit = sys.argv[5] if len(sys.argv) > 5 else "cm"
m = vf.read_bvh(bvh, unit=unit)
a = vf.read_amc(amc, asf=asf)
assert vf.parse_asf(asf).skeleton.n_joints == a.skeleton.n_joints
for motion, name in ((m, "bvh"), (a, "amc")):
    for u in ("cm", "inch/0.45"):
        p = vf.write_bvh(motion, Path(out) / f"{name}_{u.replace('/', '_')}.bvh", unit=u)
        back = vf.read_bvh(p, unit=u)
        assert back.n_frames == motion.n_frames, (name, u)
        np.testing.assert_allclose(back.root_translation, motion.root_translation, atol=1e-6)
bad = sorted(n for n, mod in sys.modules.items() if mod is not None
             and (n.split('.')[0] in ('scipy', 'tqdm', 'pxr')
                  or n.startswith(('varimo.trainer', 'varimo.exporters'))))
print('OK', m.n_frames, m.skeleton.n_joints, a.n_frames, a.skeleton.n_joints, bad)
"""


def _outside_imports(source: str, where: str) -> list[str]:
    """``where:line: module`` for every absolute import in ``source`` that is not allowed."""
    found = []
    for node in ast.walk(ast.parse(source, filename=where)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            found.append((node.lineno, node.module))
    return [f"{where}:{line}: {module}" for line, module in sorted(found)
            if module.split(".")[0] not in sys.stdlib_module_names
            and not any(module == a or module.startswith(a + ".") for a in ALLOWED)]


def test_import_rule_itself():
    """The rule rejects what it must (so the static test below can fail)."""
    source = ("import numpy as np\nfrom . import units\nimport json\n"
              "from varimo.runtime.errors import FormatError\n"
              "def g():\n    from scipy import optimize\nimport varimo.trainer.takes\n")
    assert _outside_imports(source, "x.py") == ["x.py:6: scipy", "x.py:7: varimo.trainer.takes"]


def test_formats_modules_import_only_numpy_stdlib_and_runtime():
    files = sorted(FORMATS.glob("**/*.py"))
    assert len(files) >= 5  # the package's modules are all there
    bad = [b for f in files for b in _outside_imports(f.read_text(encoding="utf-8"),
                                                       str(f.relative_to(REPO)))]
    assert not bad, ("formats/ must import NumPy, the standard library and varimo.runtime "
                     "only:\n" + "\n".join(bad))


def _child(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + CHILD, *map(str, args)],
                          capture_output=True, text=True, timeout=300, cwd=REPO)


def test_blocker_blocks():
    """The child really cannot import SciPy or the trainer (else the tests below prove nothing)."""
    for mod in ("scipy.optimize", "varimo.trainer", "varimo.trainer.takes"):
        code = BLOCKER + f"try:\n    import {mod}\nexcept ImportError:\n    print('blocked')\n"
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=300, cwd=REPO)
        assert r.stdout == "blocked\n", (mod, r.stdout, r.stderr)


def test_read_and_write_small_files_without_scipy(tmp_path):
    bvh = tmp_path / "small.bvh"
    bvh.write_text(SMALL)
    asf = tmp_path / "tiny.asf"
    asf.write_text(TINY_ASF)
    amc = tmp_path / "tiny_01.amc"
    amc.write_text(TINY_AMC)
    r = _child(bvh, amc, asf, tmp_path)
    assert r.returncode == 0, r.stderr
    assert "OK 2 4 2 3 []" in r.stdout


def test_read_and_write_real_takes_without_scipy(tmp_path):
    bvh = mocap_path("cmu-3dsmax-bvh", "131_01.bvh")
    amc = mocap_path("hdm05", "hopBothLegs1hops", "HDM_bd_hopBothLegs1hops_009_120.amc")
    asf = mocap_path("hdm05", "HDM_bd.asf")
    r = _child(bvh, amc, asf, tmp_path, "inch/0.45")
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("OK ") and r.stdout.rstrip().endswith("[]"), r.stdout
