"""``varimo.runtime`` needs NumPy and the standard library only.

- Statically: every import in every module under ``runtime/`` (top level or inside functions)
  is NumPy, the standard library, or the runtime itself.
- Dynamically: in a subprocess where SciPy, usd-core (pxr), pygltflib, trimesh, pyrender (and
  the trainer and exporters) cannot be imported, ``import varimo.runtime``, load a model the
  trainer saved in this process and sample with it; ``samples/print_pose.py`` runs there too.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, mocap_path

RUNTIME = REPO / "runtime"
BLOCKED = ("scipy", "pxr", "pygltflib", "trimesh", "pyrender", "tqdm", "matplotlib", "imageio",
           "sklearn", "varimo.trainer", "varimo.exporters", "varimo.commands")

#: prepended to the child's code: any import of a blocked module (or a submodule) fails
BLOCKER = f"""
import sys
class _Block:
    BLOCKED = {BLOCKED!r}
    def find_spec(self, name, path=None, target=None):
        if any(name == b or name.startswith(b + '.') for b in self.BLOCKED):
            raise ImportError(f'{{name}} is blocked: varimo.runtime must run on NumPy alone')
        return None
sys.meta_path.insert(0, _Block())
"""


def _imports(tree: ast.AST) -> list[tuple[int, str, int]]:
    """(line, module, relative level) of every import statement in ``tree``."""
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, 0) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            out.append((node.lineno, node.module or "", node.level))
    return out


def allowed(module: str, level: int) -> bool:
    if level > 0:  # relative: inside varimo.runtime (the package has no parent imports)
        return True
    top = module.split(".")[0]
    return (top == "numpy" or top in sys.stdlib_module_names or top == "__future__"
            or module == "varimo.runtime" or module.startswith("varimo.runtime."))


def test_allowed_rule_itself():
    """The rule rejects what it must (so the static test below can fail)."""
    assert allowed("numpy.linalg", 0) and allowed("json", 0) and allowed("errors", 1)
    assert allowed("varimo.runtime.rotations", 0)
    for bad in ("scipy", "scipy.linalg", "varimo.trainer.slfm", "varimo", "tqdm", "pxr"):
        assert not allowed(bad, 0), bad
    tree = ast.parse("def f():\n    from scipy import linalg\nimport numpy as np\n")
    assert [m for _, m, lv in _imports(tree) if not allowed(m, lv)] == ["scipy"]


def test_runtime_modules_import_only_numpy_and_stdlib():
    files = sorted(RUNTIME.glob("**/*.py"))
    assert len(files) >= 10  # the runtime's modules are all there
    bad = []
    for f in files:
        tree = ast.parse(f.read_text(encoding="utf-8"), filename=str(f))
        for line, module, level in _imports(tree):
            if not allowed(module, level):
                bad.append(f"{f.relative_to(REPO)}:{line}: imports {module!r}")
    assert not bad, "runtime/ must import NumPy and the standard library only:\n" + "\n".join(bad)


def _child(code: str, *args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + code, *args], capture_output=True,
                          text=True, timeout=300, cwd=cwd)


def test_blocker_blocks():
    """The child really cannot import what is blocked (else the next test proves nothing)."""
    r = _child("import scipy")
    assert r.returncode != 0 and "blocked" in r.stderr
    r = _child("import varimo.trainer.trainer")
    assert r.returncode != 0 and "blocked" in r.stderr


@pytest.fixture(scope="module")
def model_file(tmp_path_factory) -> Path:
    """A tiny model of two CMU 07 walks, trained and saved here (with SciPy)."""
    from varimo.trainer.options import TrainOptions
    from varimo.trainer.takes import load_takes
    from varimo.trainer.trainer import Trainer

    takes = load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in ("07_01.bvh", "07_02.bvh")])
    trainer = Trainer(TrainOptions(n_inducing=8, stride=16, max_iter=10)).fit(takes)
    path = tmp_path_factory.mktemp("numpy_only") / "tiny.npz"
    trainer.save(path)
    return path


def test_runtime_loads_and_samples_without_scipy_or_exporters(model_file, tmp_path):
    from varimo.runtime.model import load

    code = """
import sys
import numpy as np
import varimo.runtime
from varimo.runtime.model import load
model = load(sys.argv[1])
v = model.sample(2, 12, seed=5)
np.save(sys.argv[2], np.concatenate([v.root_translation.ravel(), v.rotations.ravel()]))
loaded = sorted(m for m in sys.modules if m.split('.')[0] in
                ('scipy', 'pxr', 'pygltflib', 'trimesh', 'pyrender', 'tqdm'))
bad = sorted(m for m in sys.modules if m.startswith(('varimo.trainer', 'varimo.exporters')))
print('OK', v.root_translation.shape, v.rotations.shape, loaded, bad)
"""
    out = tmp_path / "child.npy"
    r = _child(code, str(model_file), str(out))
    assert r.returncode == 0, r.stderr
    assert "OK (2, 12, 3) (2, 12, 43, 4) [] []" in r.stdout
    # the child's variants equal the parent's (same model, same seed): nothing was swapped out
    v = load(model_file).sample(2, 12, seed=5)
    want = np.concatenate([v.root_translation.ravel(), v.rotations.ravel()])
    np.testing.assert_array_equal(np.load(out), want)


def test_print_pose_sample_runs_on_numpy_alone(model_file):
    script = REPO / "samples" / "print_pose.py"
    code = ("import runpy, sys; sys.argv = [sys.argv[0]] + sys.argv[1:]; "
            f"runpy.run_path({str(script)!r}, run_name='__main__')")
    r = _child(code, str(model_file), "--frames", "6")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "43 joints at 120 fps" in lines[0]
    assert lines[1].split()[:3] == ["frame", "t", "(s)"] and "rShin" in lines[1]
    rows = [s.split() for s in lines[2:]]
    assert [int(r[0]) for r in rows] == list(range(6))
    assert all(np.isfinite(float(x)) for r in rows for x in r)
