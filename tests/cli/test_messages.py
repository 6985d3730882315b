"""The command line's messages (issue 16): a mistyped flag gets the subcommand's usage and the
closest flag, ``--debug`` works after the subcommand, outputs that cannot be written are refused
before any work, a take given as a model says what it is, and no raw ``[Errno N]`` text."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.cli.helpers import assert_clear_error, varimo
from varimo import cli, cli_args

SAMPLE = Path(__file__).resolve().parents[2] / "samples" / "cmu07_walk.npz"


def test_a_mistyped_flag_names_the_subcommand_and_the_closest_flag(tmp_path):
    r = varimo("train", tmp_path, "-o", tmp_path / "w.npz", "--inducng", "8")
    assert r.returncode == 2
    assert "usage: varimo train" in r.stderr
    assert "did you mean --inducing?" in r.stderr
    r = varimo("sample", SAMPLE, "-o", tmp_path, "--sed", "3")
    assert "usage: varimo sample" in r.stderr and "did you mean --seed?" in r.stderr


def test_debug_is_accepted_after_the_subcommand(capsys):
    assert cli.main(["info", str(SAMPLE), "--debug"]) == 0
    assert "varimo model" in capsys.readouterr().out


def test_a_take_given_as_a_model_says_what_it_is(tmp_path):
    take = tmp_path / "07_01.bvh"
    take.write_text("HIERARCHY\nROOT Hips\n{\n")
    line = assert_clear_error(varimo("sample", take, "-o", tmp_path / "out"), str(take),
                              "it is a BVH take")
    assert "pickle" not in line


def _forbid(monkeypatch, where: Path) -> None:
    """``where`` reads as unwritable (a read-only mount or a folder of another user: tests run
    as root in CI, where permission bits would not stop a write)."""
    real = os.access

    def access(path, mode, *a, **k):
        if Path(path) == where and mode & os.W_OK:
            return False
        return real(path, mode, *a, **k)

    monkeypatch.setattr(cli_args.os, "access", access)


def test_an_unwritable_output_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    _forbid(monkeypatch, ro)
    import varimo.commands.train as train_cmd

    def never(*a, **k):
        pytest.fail("training started for an output that cannot be written")

    monkeypatch.setattr(train_cmd, "_load_and_train", never)
    assert cli.main(["train", str(tmp_path), "-o", str(ro / "walk.npz")]) == 2
    err = capsys.readouterr().err
    assert f"{ro}" in err and "cannot be written" in err and "Errno" not in err
    # a folder to be created inside it counts too (sample makes its output folder)
    assert cli.main(["sample", str(SAMPLE), "-o", str(ro / "new" / "variants")]) == 2
    assert "cannot be written" in capsys.readouterr().err


def test_os_errors_read_without_errno_text():
    exc = OSError(30, "Read-only file system", "/mnt/ro/walk.npz")
    assert cli._os_message(exc) == "/mnt/ro/walk.npz: read-only file system"


def test_export_of_a_folder_to_one_file_name_says_how(tmp_path):
    takes = tmp_path / "takes"
    takes.mkdir()
    src = Path(__file__).resolve().parents[2] / "tests" / "exporters"
    bvh = next(iter(sorted(src.rglob("*.bvh"))), None)
    if bvh is None:
        from tests.conftest import mocap_path

        bvh = mocap_path("cmu-daz-bvh", "07") / "07_01.bvh"
    (takes / "a.bvh").write_bytes(bvh.read_bytes())
    r = varimo("export", takes, "--to", "glb", "-o", tmp_path / "one.glb")
    assert_clear_error(r, "one.glb", "--crowd")
    assert not (tmp_path / "one.glb").exists()


def test_the_variant_cap_is_explained(tmp_path, capsys):
    assert cli.main(["sample", str(SAMPLE), "-n", "5000", "-o", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "1 to 1000" in err and "varimo bake" in err
