"""Training on a real two-worker Dask cluster (issue 14): the model file is the same byte for
byte as in-process training; a fit that raises on a worker stops the training with an error
naming the joint and the takes, and no model file is written; ``--each`` trains one model per
folder, a bad folder failing alone."""

from __future__ import annotations

import numpy as np
import pytest

from tests.conftest import TINY, TINY_TAKES, mocap_path
from varimo import cli
from varimo.cluster import open_pool

pytestmark = pytest.mark.mocap

TINY_ARGS = ["--inducing", "8", "--stride", "16", "--max-iter", "10", "--set", "calibrate=0"]


def _takes():
    from varimo.trainer import load_takes

    return load_takes([mocap_path("cmu-daz-bvh", "07", t) for t in TINY_TAKES])


@pytest.mark.parametrize("dynamics", ["phase", "paper"])
def test_the_model_file_is_the_same_on_a_cluster(dask_cluster, tmp_path, dynamics):
    from varimo.trainer import Trainer, TrainOptions

    takes = _takes()
    files = {}
    for spec in ("none", dask_cluster[0]):
        with open_pool(spec, quiet=True) as pool:
            out = tmp_path / f"{dynamics}_{pool.workers}.npz"
            Trainer(TrainOptions(dynamics=dynamics, **TINY), pool=pool).fit(takes).save(out)
            files[spec] = out.read_bytes()
    assert files["none"] == files[dask_cluster[0]]


def _break_fits(joint: str) -> None:
    """On a worker: the fit of ``joint`` fails as a singular fit would."""
    from varimo.trainer import phase_fit

    real = getattr(phase_fit, "_real_fit_unit", phase_fit.fit_unit)
    phase_fit._real_fit_unit = real

    def fit_unit(name, *args, **kwargs):
        if name == joint:
            raise np.linalg.LinAlgError("Matrix is not positive definite")
        return real(name, *args, **kwargs)

    phase_fit.fit_unit = fit_unit


def _mend_fits() -> None:
    from varimo.trainer import phase_fit

    phase_fit.fit_unit = getattr(phase_fit, "_real_fit_unit", phase_fit.fit_unit)


def test_a_fit_failing_on_a_worker_names_joint_and_takes(dask_cluster, tmp_path, capsys):
    address, client = dask_cluster
    out = tmp_path / "walk.npz"
    walks = [str(mocap_path("cmu-daz-bvh", "07", t)) for t in TINY_TAKES]
    client.run(_break_fits, "rThigh")
    try:
        code = cli.main(["train", *walks, "-o", str(out), *TINY_ARGS, "--scheduler", address])
    finally:
        client.run(_mend_fits)
    err = capsys.readouterr().err
    assert code == 2
    assert ("fitting joint rThigh (unit 36) on takes 07_01, 07_02 failed: LinAlgError: "
            "Matrix is not positive definite") in err
    assert not out.exists() and not list(tmp_path.iterdir())  # no model, no temporary file


def test_each_trains_every_folder_and_a_bad_one_fails_alone(dask_cluster, tmp_path, capsys):
    folders = {}
    for action, names in (("walk", TINY_TAKES), ("run", ("09_01.bvh", "09_02.bvh"))):
        d = tmp_path / "takes" / action
        d.mkdir(parents=True)
        for n in names:
            (d / n).symlink_to(mocap_path("cmu-daz-bvh", n[:2], n))
        folders[action] = d
    bad = tmp_path / "takes" / "broken"
    bad.mkdir()
    (bad / "a.bvh").write_text("HIERARCHY\nROOT hip\n")
    models = tmp_path / "models"
    code = cli.main(["train", str(folders["walk"]), str(bad), str(folders["run"]), "--each",
                     "-o", str(models), *TINY_ARGS, "--scheduler", dask_cluster[0]])
    out = capsys.readouterr().out
    assert code == 1  # one action failed
    assert sorted(p.name for p in models.iterdir()) == ["run.npz", "walk.npz"]
    assert "trained 2 of 3 actions" in out
    table = out[out.index("trained 2 of 3"):]
    assert "broken" in table and "FAILED:" in table and "a.bvh" in table
    # the same model as trained alone, in process
    alone = tmp_path / "walk_alone.npz"
    assert cli.main(["train", str(folders["walk"]), "-o", str(alone), *TINY_ARGS,
                     "--scheduler", "none"]) == 0
    assert (models / "walk.npz").read_bytes() == alone.read_bytes()


def test_each_refuses_a_model_file_and_twin_folder_names(tmp_path, capsys):
    a, b = tmp_path / "x" / "walk", tmp_path / "y" / "walk"
    a.mkdir(parents=True)
    b.mkdir(parents=True)
    assert cli.main(["train", str(a), "--each", "-o", str(tmp_path / "m.npz")]) == 2
    assert "with --each, -o names a folder" in capsys.readouterr().err
    assert cli.main(["train", str(a), str(b), "--each", "-o", str(tmp_path / "m")]) == 2
    assert "several folders are called walk" in capsys.readouterr().err
