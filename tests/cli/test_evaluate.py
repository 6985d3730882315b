"""``varimo evaluate`` on real CMU 07 walks with tiny settings, and the report writer."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import mocap_path
from varimo.cli import main
from varimo.trainer.evaluate.report_writer import (
    REQUIRED,
    MarkdownReport,
    clean_metrics,
    markdown_table,
    metric_bars,
    write_metrics_json,
)

KEYS = ("nlpd", "coverage", "local_diversity", "global_diversity", "pairwise_dtw",
        "nearest_take_distance", "jerk_ratio", "foot_skate_cm_s", "c2st_accuracy",
        "one_nn_accuracy", "out_of_range_fraction")
TINY = ["--variants", "3", "--seconds", "2", "--inducing", "8", "--stride", "8",
        "--max-iter", "30", "--holdout", "1"]


def _walks() -> list[str]:
    return [str(mocap_path("cmu-daz-bvh", "07", f"07_{i:02d}.bvh")) for i in (1, 2, 3, 6)]


def _preview_works() -> bool:
    try:
        from varimo.exporters import preview

        preview.save_png  # noqa: B018
    except ImportError:
        return False
    return True


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> tuple[Path, float]:
    out = tmp_path_factory.mktemp("eval")
    code = main(["evaluate", *_walks(), *TINY, "--stability-minutes", "0", "-o", str(out)])
    assert code == 0
    return out, 0.0


@pytest.mark.slow
def test_evaluate_writes_every_metric_for_every_method(run) -> None:
    out, _ = run
    data = json.loads((out / "metrics.json").read_text())
    assert set(data) == {"slfm", "gp", "lau", "perlin", "mocap"}
    for method, values in data.items():
        assert set(KEYS) <= set(values), method
        for k in KEYS:
            v = values[k]
            assert v is None or (isinstance(v, float | int) and math.isfinite(v)), (method, k)
    for method in ("slfm", "gp", "lau"):
        assert isinstance(data[method]["nlpd"], float)
    assert data["perlin"]["nlpd"] is None and data["mocap"]["nlpd"] is None
    # every generator gets real numbers for the variant metrics
    for method in ("slfm", "gp", "lau", "perlin"):
        for k in ("coverage", "local_diversity", "pairwise_dtw", "jerk_ratio", "c2st_accuracy"):
            assert isinstance(data[method][k], float), (method, k)
    assert 0.0 <= data["mocap"]["coverage"] <= 1.0
    for method in ("slfm", "gp", "lau", "perlin"):
        assert 0.0 <= data[method]["one_nn_accuracy"] <= 1.0, method
    # mocap: the one held-out take is the "generated" class, and a class of one sequence has
    # no other sequence of its own to be near (the test needs two): n/a, not a crash
    assert data["mocap"]["one_nn_accuracy"] is None


@pytest.mark.slow
def test_evaluate_scores_on_the_floor_the_models_sample_on(run) -> None:
    out, _ = run
    data = json.loads((out / "metrics.json").read_text())
    # the reference takes are levelled as training levels them: the held-out take's own feet
    # and the SLFM's cleaned-up feet rarely read as below the floor (unlevelled, 82 % of the
    # SLFM's foot-frames did on the CMU walks); 0.1 leaves room for the toes of a few frames
    for method in ("mocap", "slfm"):
        assert data[method]["floor_penetration_fraction"] < 0.1, method
    # the real-against-real 1-NN line from interleaved halves (07_01, 07_03 against 07_02,
    # 07_06) is reported beside the table
    line = json.loads((out / "run.json").read_text())["settings"]["one_nn_real_line"]
    assert 0.0 <= line <= 1.0
    assert "1-NN two-sample accuracy of real against real" in (out / "report.md").read_text()


def test_reference_takes_are_levelled_as_training_levels_them() -> None:
    from varimo.commands.evaluate import reference_takes
    from varimo.runtime.resample import resample
    from varimo.trainer.evaluate.naturalness import FootReference
    from varimo.trainer.takes import load_takes

    takes = [resample(m, 30.0) for m in load_takes(
        [str(mocap_path("cmu-daz-bvh", "07", f"07_{i:02d}.bvh")) for i in range(1, 12)])]

    def below(ref: list) -> float:
        feet = FootReference.from_takes(ref[:-2])
        return feet.measure(ref[-2:])["floor_penetration_fraction"]

    # the floors of the CMU takes tilt and differ: unlevelled, the two held-out walks put 11 %
    # of their foot-frames below the training takes' floor; levelled, 1 %
    assert below(reference_takes(takes, True)) < 0.05 < below(reference_takes(takes, False))
    assert reference_takes(takes, False) == takes


@pytest.mark.slow
def test_evaluate_writes_the_report_and_plots(run) -> None:
    out, _ = run
    report = (out / "report.md").read_text()
    for method in ("slfm", "gp", "lau", "perlin", "mocap"):
        assert f"| {method} " in report or f" {method} |" in report
    assert "Perlin noise is not a predictive model" in report  # why its NLPD is missing
    assert "Skipped (`--stability-minutes 0`)" in report
    pngs = ["metrics.png"] + [f"figure5_{m}.png" for m in ("slfm", "gp", "lau", "perlin")]
    run_info = json.loads((out / "run.json").read_text())
    previews = [f"preview_{m}.png" for m in ("slfm", "gp", "lau", "perlin")]
    if _preview_works() and not any("preview" in n for n in run_info["notes"]):
        pngs += previews
    for name in pngs:
        p = out / name
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f"]({name})" in report, name
    assert not (out / "stability.json").exists()
    # the Lau table lists a kernel chosen from the grid for every unit
    assert "| hip | " in report
    assert set(run_info["methods"]["lau"]["chosen"]) == set(run_info["methods"]["lau"]["nlpd"])


@pytest.mark.slow
def test_evaluate_is_deterministic_and_scores_stability(tmp_path) -> None:
    args = [*_walks(), *TINY, "--methods", "lau,perlin", "--stability-minutes", "0.05",
            "--no-previews", "--no-level"]
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["evaluate", *args, "-o", str(a)]) == 0
    assert main(["evaluate", *args, "-o", str(b)]) == 0
    assert (a / "metrics.json").read_bytes() == (b / "metrics.json").read_bytes()
    stab = json.loads((a / "stability.json").read_text())
    assert set(stab) == {"lau", "perlin"}
    assert set(KEYS) <= set(stab["lau"])
    assert isinstance(stab["lau"]["coverage"], float)
    assert "cannot outlast" in stab["perlin"]["error"]
    assert (a / "stability.png").exists()
    data = json.loads((a / "metrics.json").read_text())
    assert set(data) == {"lau", "perlin", "mocap"}
    assert json.loads((a / "run.json").read_text())["settings"]["level"] is False


@pytest.mark.parametrize("extra, message", [
    (["--methods", "slfm,bogus"], "--methods"),
    (["--holdout", "3"], "leave 1 to train on"),
    (["--seconds", "0"], "--seconds"),
])
def test_evaluate_refuses_bad_arguments(tmp_path, capsys, extra, message) -> None:
    code = main(["evaluate", *_walks(), "--holdout", "1", *extra, "-o", str(tmp_path)])
    assert code == 2
    assert message in capsys.readouterr().err


# ---------------------------------------------------------------------------- report writer
def test_metrics_json_writes_null_for_missing_and_non_finite(tmp_path) -> None:
    m = {"a": {"nlpd": float("nan"), "coverage": 0.5, "jerk_ratio": float("inf")},
         "b": {"nlpd": None, "coverage": np.float64(1.0), "extra": 3}}
    data = json.loads(write_metrics_json(tmp_path / "m.json", m).read_text())
    assert data["a"]["nlpd"] is None and data["a"]["jerk_ratio"] is None
    assert data["a"]["coverage"] == 0.5 and data["b"]["coverage"] == 1.0
    assert data["b"]["extra"] == 3.0
    assert set(REQUIRED) <= set(data["a"]) and data["a"]["c2st_accuracy"] is None
    assert clean_metrics({"x": {"coverage": "n/a"}})["x"]["coverage"] is None


def test_markdown_table_and_bars(tmp_path) -> None:
    m = {"slfm": {"coverage": 0.25, "nlpd": -3.0}, "perlin": {"coverage": 0.5, "nlpd": None}}
    table = markdown_table(m, keys=["coverage", "nlpd"])
    lines = table.splitlines()
    assert lines[0] == "| metric | slfm | perlin | good |"
    assert "| 0.25 | 0.5 |" in lines[2] and "| -3 | n/a |" in lines[3]
    png = metric_bars(m, tmp_path / "bars.png", keys=["coverage", "nlpd"])
    assert png.read_bytes()[:4] == b"\x89PNG"
    rep = MarkdownReport("t").heading("h").table(m, keys=["coverage"]).image(png, "cap", tmp_path)
    text = rep.write(tmp_path / "r.md").read_text()
    assert "![cap](bars.png)" in text and text.startswith("# t\n")


def test_unscorable_variants_are_a_result_not_a_crash() -> None:
    from varimo.commands.evaluate import _score
    from varimo.trainer.takes import load_takes

    walks = load_takes(_walks()[:2])
    short = [m.slice(0, 12) for m in walks]  # 0.1 s: shorter than every metric window
    out = _score(walks, short, None, 0)
    assert set(out) == {"error"} and "ValueError" in out["error"]
    broken = walks[0].slice(0, 40)
    broken.rotations[5] = np.nan
    assert "non-finite" in _score(walks, [broken], None, 0)["error"]
