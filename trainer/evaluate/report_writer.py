"""Writing an evaluation: ``metrics.json``, markdown tables and a metric bar chart (matplotlib).

The numbers come from ``evaluate_motions`` (one dict per method) plus the held-out NLPD; this
module only formats them. Missing or non-finite numbers are written as JSON ``null`` and shown as
"n/a" in tables and plots, with the reason given by the caller.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from varimo.runtime.atomic import write_text

from ..baselines.kernel_regression import NEIGHBOURS, RIDGES, WIDTHS
from .figure import save_figure

#: The metrics every method reports: key, label, and what a good value is.
METRICS: tuple[tuple[str, str, str], ...] = (
    ("nlpd", "held-out one-step NLPD (nats/row, mean over joints)", "lower"),
    ("nlpd_median", "held-out one-step NLPD, median over joints", "lower"),
    ("coverage", "coverage of training windows", "higher"),
    ("local_diversity", "local diversity (0.5 s windows)", "higher = copies less"),
    ("global_diversity", "global diversity (>= 1 s segments)", "higher = copies less"),
    ("pairwise_dtw", "mean pairwise DTW between variants", "higher = more varied"),
    ("nearest_take_distance", "DTW distance to the nearest training take", "near mocap"),
    ("jerk_ratio", "jerk / training jerk", "near 1"),
    ("foot_skate_cm_s", "foot skating (cm/s of contact)", "near mocap (lower)"),
    ("floor_penetration_cm", "floor penetration (cm)", "lower"),
    ("c2st_accuracy", "two-sample classifier accuracy", "near 0.5"),
    ("one_nn_accuracy", "1-NN two-sample accuracy across sequences",
     "near the real line; below = copies"),
    ("out_of_range_fraction", "joint angles outside the training range", "lower"),
)
REQUIRED = tuple(k for k, _, _ in METRICS if k not in ("floor_penetration_cm", "nlpd_median"))
LABELS = {k: label for k, label, _ in METRICS}
GOOD = {k: good for k, _, good in METRICS}


def clean(value: Any) -> float | None:
    """A finite float, or None for None / NaN / infinity / non-numbers."""
    try:
        f = float(value)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def clean_metrics(metrics: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per method, every metric as a finite float or None; every ``REQUIRED`` key present. An
    ``"error"`` entry (why a method has no numbers) is kept as text."""
    out: dict[str, dict[str, Any]] = {}
    for method, values in metrics.items():
        row: dict[str, Any] = {k: clean(values.get(k)) for k in REQUIRED}
        row.update({k: clean(v) for k, v in values.items() if k not in row and k != "error"})
        if values.get("error") is not None:
            row["error"] = str(values["error"])
        out[method] = row
    return out


def write_metrics_json(path: str | Path, metrics: Mapping[str, Mapping[str, Any]],
                       meta: Mapping[str, Any] | None = None) -> Path:
    """Write ``{method: {metric: number or null}}`` (and ``"_meta"`` when given) as JSON."""
    data: dict[str, Any] = dict(clean_metrics(metrics))
    if meta:
        data["_meta"] = dict(meta)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")
    return path


def _set(values: Sequence[float]) -> str:
    return "{" + ", ".join(f"{v:g}" for v in values) + "}"


def _fmt(v: float | None) -> str:
    if v is None:
        return "n/a"
    if v == 0:
        return "0"
    a = abs(v)
    return f"{v:.3g}" if a < 1e-2 or a >= 1e4 else f"{v:.3f}".rstrip("0").rstrip(".")


def markdown_table(metrics: Mapping[str, Mapping[str, Any]],
                   keys: Sequence[str] | None = None,
                   methods: Sequence[str] | None = None) -> str:
    """A markdown table: one row per metric, one column per method, and what a good value is."""
    m = clean_metrics(metrics)
    methods = list(methods or m)
    keys = list(keys or [k for k, _, _ in METRICS])
    lines = ["| metric | " + " | ".join(methods) + " | good |",
             "|---|" + "---:|" * len(methods) + "---|"]
    for k in keys:
        cells = [_fmt(m.get(meth, {}).get(k)) for meth in methods]
        lines.append(f"| {LABELS.get(k, k)} (`{k}`) | " + " | ".join(cells)
                     + f" | {GOOD.get(k, '')} |")
    return "\n".join(lines)


def metric_bars(metrics: Mapping[str, Mapping[str, Any]], path: str | Path,
                keys: Sequence[str] | None = None, methods: Sequence[str] | None = None,
                title: str | None = None, columns: int = 4) -> Path:
    """A PNG with one bar panel per metric (bars: methods; "n/a" where a value is missing)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m = clean_metrics(metrics)
    methods = list(methods or m)
    keys = list(keys or [k for k, _, _ in METRICS])
    cols = max(1, min(int(columns), len(keys)))
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), dpi=100,
                             squeeze=False)
    colours = plt.get_cmap("tab10").colors
    for n, ax in enumerate(axes.flat):
        if n >= len(keys):
            ax.axis("off")
            continue
        k = keys[n]
        vals = [m.get(meth, {}).get(k) for meth in methods]
        x = range(len(methods))
        ax.bar(x, [0.0 if v is None else v for v in vals],
               color=[colours[i % len(colours)] for i in x])
        for i, v in enumerate(vals):
            if v is None:
                ax.text(i, 0.0, "n/a", ha="center", va="bottom", fontsize=7)
        ax.set_xticks(list(x), methods, fontsize=7, rotation=30)
        ax.set_title(k, fontsize=8)
        ax.tick_params(axis="y", labelsize=7)
        ax.axhline(0.0, color="0.3", lw=0.6)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path)


class MarkdownReport:
    """A report built section by section and written as one markdown file."""

    def __init__(self, title: str):
        self.parts: list[str] = [f"# {title}", ""]

    def heading(self, text: str, level: int = 2) -> MarkdownReport:
        self.parts += ["#" * level + " " + text, ""]
        return self

    def text(self, text: str) -> MarkdownReport:
        self.parts += [text.rstrip(), ""]
        return self

    def bullets(self, items: Sequence[str]) -> MarkdownReport:
        self.parts += [f"- {it}" for it in items] + [""]
        return self

    def table(self, metrics: Mapping[str, Mapping[str, Any]], keys: Sequence[str] | None = None,
              methods: Sequence[str] | None = None) -> MarkdownReport:
        self.parts += [markdown_table(metrics, keys, methods), ""]
        return self

    def image(self, path: str | Path, caption: str, relative_to: str | Path) -> MarkdownReport:
        rel = Path(path).resolve().relative_to(Path(relative_to).resolve())
        self.parts += [f"![{caption}]({rel.as_posix()})", "", f"*{caption}*", ""]
        return self

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, "\n".join(self.parts).rstrip() + "\n")  # complete or absent
        return path


MEANINGS = (
    "`nlpd`: mean over joints of the one-step negative log predictive density (nats per row, "
    "joint over a unit's DOFs) of the held-out takes' t > 3 frames given their true history; "
    "lower is a better model of the data. One badly predicted joint (a held-out take unlike "
    "the training takes) dominates the mean, so the median over joints is given too.",
    "`coverage`: share of 0.5 s windows of the training takes matched by some variant window "
    "closer than the natural between-take distance tau (GANimator/GenMM).",
    "`local_diversity` / `global_diversity`: how far variant windows / segments of at least 1 s "
    "are from their nearest training counterparts (0 = a copy of the takes).",
    "`pairwise_dtw`: mean DTW distance between pairs of variants (0 = all the same); "
    "`nearest_take_distance`: mean DTW distance of a variant to its nearest training take.",
    "`jerk_ratio`: mean joint-position jerk of the variants over that of the training takes; "
    "`foot_skate_cm_s`: horizontal foot speed during contact; `out_of_range_fraction`: share of "
    "joint-angle samples outside the training range (1 degree margin).",
    "`c2st_accuracy`: cross-validated accuracy of a classifier telling windows of the held-out "
    "real takes from variant windows (0.5 = indistinguishable); for `mocap` the held-out takes "
    "are tested against the training takes.",
    "`one_nn_accuracy`: share of 1-s windows (training takes and variants, subsampled to equal "
    "counts) whose nearest window of another sequence is of their own class (0.5 = cannot "
    "tell; with few takes real against real reads below 0.5, see the line above the table; "
    "far below it = copies of the takes); for `mocap` the held-out takes are the variants.",
)


def write_evaluation_report(out: str | Path, settings: Mapping[str, Any],
                            metrics: Mapping[str, Mapping[str, Any]],
                            stability: Mapping[str, Mapping[str, Any]],
                            info: Mapping[str, Mapping[str, Any]], images: Mapping[str, Path],
                            previews: Mapping[str, Path], notes: Sequence[str],
                            no_nlpd: Mapping[str, str] | None = None) -> Path:
    """``out/report.md`` of a ``varimo evaluate`` run (tables, plots, Lau's choices, notes)."""
    out = Path(out)
    rep = MarkdownReport("varimo evaluation")
    rep.text(f"Trained on {len(settings['takes'])} takes ({', '.join(settings['takes'])}); held "
             f"out {', '.join(settings['heldout'])}. {settings['variants']} variants of "
             f"{settings['seconds']:g} s per method at {settings['fps']:g} fps, seed "
             f"{settings['seed']}. Metrics are computed at 30 Hz on 6D joint rotations and root "
             "velocity (docs/evaluation.md).")
    line = settings.get("one_nn_real_line")
    if line is not None:
        rep.text(f"1-NN two-sample accuracy of real against real (interleaved halves of all the "
                 f"takes): {_fmt(clean(line))}; read `one_nn_accuracy` against it.")
    rep.heading("Metrics").table(metrics)
    errors = [f"{m}: {v['error']}" for m, v in metrics.items() if "error" in v]
    why = [f"`{m}` has no NLPD: {r}." for m, r in (no_nlpd or {}).items() if m in metrics]
    rep.bullets(why + errors + list(MEANINGS))
    if "metrics" in images:
        rep.image(images["metrics"], "every metric, method by method", out)
    rep.heading("Figure 5: first principal component over time")
    for k, p in images.items():
        if k.startswith("figure5_"):
            rep.image(p, f"{k[8:]}: PC1 of up to 15 variants (grey) and a training take (red)",
                      out)
    if previews:
        rep.heading("Previews: variants beside training takes")
        for k, p in previews.items():
            rep.image(p, f"{k}: three variants, then two training takes (sand)", out)
    rep.heading("Stability: the last minute of a long sample")
    if stability:
        rep.text(f"Each method samples {settings['variants']} variants of "
                 f"{settings['stability_minutes']:g} minutes; the metrics are computed over the "
                 "last minute (NLPD repeats the one-step figure).")
        rep.table(stability)
        rep.bullets([f"{m}: {v['error']}" for m, v in stability.items() if "error" in v])
        if "stability" in images:
            rep.image(images["stability"], "metrics over the last minute", out)
    else:
        rep.text("Skipped (`--stability-minutes 0`).")
    chosen = info.get("lau", {}).get("chosen")
    if chosen:
        rep.heading("Lau et al. 2009: kernels chosen by leave-one-take-out cross-validation")
        rep.text("Per unit: the Gaussian kernel width h (RMS distance per standardised input), "
                 "neighbour count k and covariance ridge r (fraction of each target's variance) "
                 "with the lowest leave-one-take-out one-step NLPD of the frame differences, "
                 f"over the grid h in {_set(WIDTHS)}, k in {_set(NEIGHBOURS)}, "
                 f"r in {_set(RIDGES)}.")
        lines = ["| unit | h | k | r | held-out NLPD |", "|---|---:|---:|---:|---:|"]
        per = info["lau"].get("nlpd", {})
        for name, (h, k, r) in chosen.items():
            lines.append(f"| {name} | {h:g} | {k} | {r:g} | {_fmt(clean(per.get(name)))} |")
        rep.text("\n".join(lines))
    rep.heading("Timings")
    lines = ["| method | fit (s) | sample (s) | long sample (s) |", "|---|---:|---:|---:|"]
    for m, v in info.items():
        lines.append(f"| {m} | {v.get('fit_s', 0):.1f} | {v.get('sample_s', 0):.1f} | "
                     f"{_fmt(clean(v.get('stability_sample_s')))} |")
    rep.text("\n".join(lines))
    if notes:
        rep.heading("Notes").bullets(list(notes))
    return rep.write(out / "report.md")
