"""Issue 11's targets for natural motion, judged on the figures of ``natural.NaturalReference``.

``judge(row, takes, heldout, kind=...)`` turns one set of motions' figures (``row``, from
``score``) into verdicts against the training takes' own figures (``takes``) and the held-out
takes' (``heldout``). The targets, as the issue states them:

- two-sample: 1-NN accuracy at most 0.65 on cyclic actions (walks, runs), 0.75 on one-shot
  actions (jumps, hops, squats), against the training and the held-out takes (n/a with fewer
  than ``MIN_WINDOWS`` windows per class); the classifier at most 0.8 where a limit is given
  (the issue sets it for walks);
- every variant: at most 0.5 % of frames out of the heading-free pose range, no joint step above
  the takes' largest, the median root height of every 10-s window within 3 % of the takes';
- motion amplitude 0.9-1.1 times the takes' per DOF (read here as: the 10 % and 90 % quantiles
  over the moving DOFs inside that band); gait period and speed within 10 % (cyclic actions:
  an in-place action's speed is noise and its legs have no cycle); with ``variation`` 0 the
  thighs still swing at least 0.8 times the takes' (cyclic actions);
- feet: the slower foot at most the takes' + 0.05 m/s, the contact share within 0.1 of the
  takes';
- variety: pairwise DTW at least 0.9 times the takes', nearest-take DTW above the held-out
  takes' (no copying).

A verdict whose figure is missing (NaN) or does not apply is ``passed=None`` ("n/a").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

__all__ = ["KINDS", "MIN_WINDOWS", "Verdict", "judge", "verdict_text"]

#: Motion kinds: cyclic actions have a gait cycle and a travelling speed.
KINDS = ("cyclic", "one-shot")

#: The 1-NN test is judged only with at least this many windows per class: its accuracy then
#: scatters by sqrt(0.25 / 20) = 0.11 if the votes were independent, and by more since one
#: take's windows vote alike.
MIN_WINDOWS = 10


@dataclass(frozen=True)
class Verdict:
    """One target: what it asks, the measured value (text) and whether it holds (None: n/a)."""

    target: str
    value: str
    passed: bool | None


def verdict_text(v: Verdict) -> str:
    """PASS, FAIL or n/a."""
    return "n/a" if v.passed is None else ("PASS" if v.passed else "FAIL")


def _ok(x: float) -> bool:
    return x is not None and math.isfinite(float(x))


def _check(target: str, value: float, ok: Callable[[float], bool], fmt: str = "{:.3f}",
           applies: bool = True) -> Verdict:
    if not _ok(value):
        return Verdict(target, "n/a", None)
    text = fmt.format(value)
    return Verdict(target, text, bool(ok(value)) if applies else None)


def judge(row: Mapping[str, float], takes: Mapping[str, float],
          heldout: Mapping[str, float] | None = None, *, kind: str = "cyclic",
          c2st_limit: float | None = None,
          still: Mapping[str, float] | None = None) -> list[Verdict]:
    """Verdicts of issue 11's targets for ``row`` (see the module docstring).

    Args:
        row, takes, heldout: figures of the motions, of the training takes (``score(train,
            two_sample=False)``) and of the held-out takes (``score(heldout)``).
        kind: "cyclic" or "one-shot" (``KINDS``).
        c2st_limit: the classifier's limit (None: not judged).
        still: figures of a ``variation`` 0 sample (None: not judged).
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}; got {kind!r}")
    cyclic = kind == "cyclic"
    nn = 0.65 if cyclic else 0.75
    g = row.get
    t = takes.get
    out = []
    for key, label in (("train", "training"), ("heldout", "held-out")):
        n = g(f"one_nn_{key}_n", math.nan)
        enough = _ok(n) and n >= MIN_WINDOWS
        out.append(_check(f"1-NN vs {label} takes <= {nn}", g(f"one_nn_{key}"),
                          lambda x: x <= nn,
                          "{:.3f}" + (f" (n={n:.0f})" if _ok(n) else ""), applies=enough))
    if c2st_limit is not None:
        out.append(_check(f"classifier vs training takes <= {c2st_limit}", g("c2st_train"),
                          lambda x: x <= c2st_limit))
    out += [
        _check("out of pose range, worst variant <= 0.5 %", g("out_of_range_max"),
               lambda x: x <= 0.005, "{:.2%}"),
        _check(f"largest joint step <= takes' {t('largest_step_m', math.nan):.3f} m",
               g("largest_step_m"), lambda x: g("steps_over", 0) == 0, "{:.3f} m"),
        _check("root height of every 10-s window within 3 %", g("root_height_worst"),
               lambda x: x <= 0.03, "{:.1%} off"),
    ]
    q10, q90 = g("amplitude_q10"), g("amplitude_q90")
    out.append(Verdict("amplitude per DOF 0.9-1.1x (10-90 % of DOFs)",
                       f"{q10:.2f}-{q90:.2f} (median {g('amplitude_median'):.2f})",
                       bool(q10 >= 0.9 and q90 <= 1.1))
               if _ok(q10) and _ok(q90) else Verdict("amplitude per DOF 0.9-1.1x", "n/a", None))

    def within(key: str, rel: float, label: str, unit: str) -> Verdict:
        ref = t(key)
        return _check(f"{label} within {rel:.0%} of takes' {ref:.2f} {unit}", g(key),
                      lambda x: abs(x - ref) <= rel * abs(ref), "{:.2f} " + unit,
                      applies=cyclic and _ok(ref))

    out += [within("gait_period_s", 0.1, "gait period", "s"),
            within("speed_m_s", 0.1, "speed", "m/s")]
    if still is not None:
        ref = t("thigh_swing_rad")
        out.append(_check(f"variation 0 thigh swing >= 0.8x takes' {ref:.2f} rad",
                          still.get("thigh_swing_rad"), lambda x: x >= 0.8 * ref,
                          "{:.2f} rad", applies=cyclic and _ok(ref)))
    sf, cs = t("slower_foot_m_s", math.nan), t("contact_share", math.nan)
    out += [
        _check(f"slower foot <= takes' {sf:.2f} + 0.05 m/s", g("slower_foot_m_s"),
               lambda x: x <= sf + 0.05, "{:.2f} m/s", applies=_ok(sf)),
        _check(f"contact share within 0.1 of takes' {cs:.2f}", g("contact_share"),
               lambda x: abs(x - cs) <= 0.1, "{:.2f}", applies=_ok(cs)),
    ]
    pd = t("pairwise_dtw", math.nan)
    out.append(_check(f"pairwise DTW >= 0.9x takes' {pd:.3f}", g("pairwise_dtw"),
                      lambda x: x >= 0.9 * pd, applies=_ok(pd)))
    hd = (heldout or {}).get("nearest_take_dtw", math.nan)
    out.append(_check("nearest-take DTW > held-out takes'" + (f" {hd:.3f}" if _ok(hd) else ""),
                      g("nearest_take_dtw"), lambda x: x > hd, applies=_ok(hd)))
    return out
