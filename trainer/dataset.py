"""Training rows for the per-unit SLFMs of equation (2), from prepared takes.

A *unit* is the root (7 outputs) or a joint (3 exponential-map DOFs). Its parents J_pi are
A_i + {j_i} (section 4.2). Two choices of ours, documented in docs/model-format.md:

- The root's own inputs add the top two modelled joints of each leg (hips and knees): the legs
  drive the pelvis, and without them the root's speed and height would not follow the gait.
- The top modelled joint of each partition (the joint whose effective A_i is empty: a shoulder,
  a thigh, the abdomen) also reads the root at t-1 and t-2 for t >= 2 ("root context"). Equation
  (2) makes the partitions independent given their own past; through the root they share one
  gait phase, so over a long sample the two legs cannot drift out of step.

DOFs whose standard deviation over all training frames is below ``CONSTANT_STD`` (fingers,
eyes, the Daz collars) are held at their mean: they are not predicted, and they are dropped
from every input.

Letters: F frames, J joints, N rows, D inputs, P outputs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from varimo.runtime import features as ft
from varimo.runtime.errors import VarimoError
from varimo.runtime.partitions import Partitions, find_partitions
from varimo.runtime.recentre import recentre_reference
from varimo.runtime.resample import resample
from varimo.runtime.skeleton import Motion, Skeleton

from .levelling import LevelReport, foot_joints, level_take

#: radians (about 0.06 degrees); metres or m/s for the root's entries
CONSTANT_STD = 1e-3


@dataclass(frozen=True)
class PreparedTake:
    """One levelled take as state histories: config (F, Dc) and dynamic (F, Dd)."""

    name: str
    config: np.ndarray
    dynamic: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.config.shape[0])


@dataclass(frozen=True)
class TrainingSet:
    """Prepared takes on one skeleton with everything the trainer needs to know of them."""

    skeleton: Skeleton
    partitions: Partitions
    fps: float
    takes: list[PreparedTake]
    motions: list[Motion]
    levels: list[LevelReport]
    feet: list[int]
    modelled: np.ndarray  # (Dc,) bool: config entries that are predicted
    config_mean: np.ndarray  # (Dc,) mean over all frames (the value of held entries)
    layouts: list[ft.UnitLayout]
    dynamic_used: np.ndarray  # (Dd,) bool: dynamic entries that vary (the root's x, z do not)
    odd: tuple[str, ...] = ()  # takes unlike the others (``odd_takes``)
    #: (J, 4) the rotations the joints' config maps are measured from (``runtime/recentre.py``)
    reference: np.ndarray | None = None

    @property
    def keep(self) -> np.ndarray:
        """(Ds,) mask of informative state entries: modelled config and varying dynamics."""
        return np.concatenate([self.modelled, self.dynamic_used])

    def unit_outputs(self, unit: int) -> np.ndarray:
        """Config indices (P,) that ``unit`` predicts (its modelled DOFs)."""
        s = ft.config_slice(unit)
        idx = np.arange(s.start, s.stop)
        return idx[self.modelled[idx]]

    def held_dofs(self) -> list[str]:
        """Names of the DOFs held at their mean, for the training summary."""
        out = []
        for j, name in enumerate(self.skeleton.names):
            s = ft.config_slice(j)
            labels = ft.ROOT_OUTPUTS if j == 0 else ("x", "y", "z")
            out += [f"{name}.{lab}" for lab, k in zip(labels, range(s.start, s.stop), strict=True)
                    if not self.modelled[k]]
        return out


CONTEXTS = ("hips", "root", "none")


def build_layouts(skeleton: Skeleton, partitions: Partitions, modelled: np.ndarray,
                  context: str = "hips") -> list[ft.UnitLayout]:
    """One layout per unit that has at least one modelled DOF (the root first).

    ``context`` adds to the parents of each partition's top joint (t >= 2 only): ``"hips"``
    the top modelled joint of each leg (the other leg's, for a leg), ``"root"`` the root,
    ``"none"`` nothing (the paper's equation (2) as written).
    """
    if context not in CONTEXTS:
        raise VarimoError(f"context must be one of {CONTEXTS}; got {context!r}")

    def active(j: int) -> bool:
        s = ft.config_slice(j)
        return bool(modelled[s].any())

    legs, hips = [], []
    for leg in ("right_leg", "left_leg"):
        chain = [j for j in partitions.members(leg) if active(j)]
        legs += chain[:2]
        hips += chain[:1]
    out = [ft.UnitLayout(unit=0, ancestors=(), parents=(0, *legs))] if active(0) else []
    for j in range(1, skeleton.n_joints):
        if not active(j):
            continue
        anc = tuple(a for a in partitions.ancestors[j] if active(a))
        parents = anc + (j,)
        if not anc:
            if context == "root" and active(0):
                parents = (0,) + parents
            elif context == "hips":
                parents = tuple(h for h in hips if h != j) + parents
        out.append(ft.UnitLayout(unit=j, ancestors=anc, parents=parents))
    return out


def prepare(motions: Sequence[Motion], *, fps: float | None = None, level: bool = True,
            partitions: Partitions | None = None, context: str = "hips",
            smooth_s: float = 0.0, recentre: str | np.ndarray | None = "none") -> TrainingSet:
    """Level (and optionally resample to ``fps``) takes on one skeleton into a TrainingSet.
    ``recentre``: a ``recentre.MODES`` name (the reference rotations found on these takes),
    or the reference rotations (J, 4) themselves (held-out takes measured as the training
    takes are), or None."""
    if not motions:
        raise VarimoError("no takes to train on")
    skel = motions[0].skeleton
    parts = partitions or find_partitions(skel)
    feet = foot_joints(skel, parts)
    rate = float(fps or motions[0].fps)
    if rate <= 0:
        raise VarimoError(f"fps must be positive; got {fps}")
    levelled, levels, takes = [], [], []
    for m in motions:
        if fps and abs(m.fps - rate) > 1e-9:
            m = resample(m, rate)
        if m.n_frames < 4:
            raise VarimoError(f"{m.source or m.name}: {m.n_frames} frames; equation (2) needs at "
                              "least 4 frames per take")
        if level:
            m, rep = level_take(m, feet)
            levels.append(rep)
        levelled.append(m)
    ref = recentre_reference(np.concatenate([m.rotations for m in levelled]), recentre) if (
        isinstance(recentre, str)) else recentre
    for m in levelled:
        cfg = ft.motion_config(m.rotations, m.root_translation, m.fps, smooth_s, ref)
        takes.append(PreparedTake(m.name, cfg, ft.dynamic_features(skel, cfg, m.fps, ref)))
    allc = np.concatenate([t.config for t in takes])
    modelled = allc.std(0) >= CONSTANT_STD
    layouts = build_layouts(skel, parts, modelled, context)
    alld = np.concatenate([t.dynamic for t in takes])
    return TrainingSet(skel, parts, rate, takes, levelled, levels, feet, modelled,
                       allc.mean(0), layouts, alld.std(0) >= CONSTANT_STD,
                       tuple(odd_takes(levelled, feet)), ref)


def odd_takes(motions: Sequence[Motion], feet: list[int]) -> list[str]:
    """Sentences naming takes that do not look like the others (robust z-score above 4 on the
    ground speed of the root or the height the feet lift to, with the spread at least 10 % of
    the median), for the training summary.

    A take of another action in a training set (the CMU 07_12 "brisk walk" moves its root at
    3.3 m/s and lifts its feet 70 cm, against 1.0-1.4 m/s and about 15 cm for the other
    walks) becomes part of the learned distribution and can take over long samples.
    """
    return [f"{motions[i].name}: {why}; it may be another action, a wrong frame rate or a "
            "broken conversion (consider leaving it out)" for i, why in _odd_flags(motions, feet)]


def _odd_flags(motions: Sequence[Motion], feet: list[int]) -> list[tuple[int, str]]:
    """(index into ``motions``, what is odd) of each flag ``odd_takes`` raises."""
    if len(motions) < 4:
        return []
    from varimo.runtime.kinematics import forward_kinematics

    speed, lift = [], []
    for m in motions:
        d = np.linalg.norm(np.diff(m.root_translation[:, [0, 2]], axis=0), axis=-1) * m.fps
        speed.append(float(np.median(d)))
        y = forward_kinematics(m.skeleton, m.rotations, m.root_translation)[0][:, feet, 1]
        lift.append(float(np.percentile(y, 95) - np.percentile(y, 5)))
    out = []
    for name, vals, unit in (("root ground speed", speed, "m/s"), ("foot lift", lift, "m")):
        v = np.asarray(vals)
        med = float(np.median(v))
        # the spread is at least 10 % of the median: takes of one action that agree closely
        # (the five CMU ASF/AMC walks lift their feet 18.8-20.4 cm, a MAD of 2 mm) would
        # otherwise flag a take for 1 cm; a flagged take is 40 % off at least
        mad = max(1.4826 * float(np.median(np.abs(v - med))), 0.1 * abs(med)) or 1e-9
        for i, x in enumerate(v):
            if abs(x - med) / mad > 4.0:
                out.append((i, f"{name} {x:.2f} {unit} against a median of {med:.2f} {unit} "
                               "over the takes"))
    return out


def split_odd(motions: Sequence[Motion], *, level: bool = True,
              partitions: Partitions | None = None
              ) -> tuple[list[Motion], list[Motion], list[str]]:
    """(kept takes, left-out takes, one sentence per left-out take saying why): the takes
    ``odd_takes`` flags, decided once on all of ``motions`` (levelled first when ``level``, as
    ``prepare`` would), are left out. Call it before ``prepare`` on the kept takes."""
    if len(motions) < 4:
        return list(motions), [], []
    skel = motions[0].skeleton
    feet = foot_joints(skel, partitions or find_partitions(skel))
    seen = [level_take(m, feet)[0] if level else m for m in motions]
    why: dict[int, list[str]] = {}
    for i, text in _odd_flags(seen, feet):
        why.setdefault(i, []).append(text)
    return ([m for i, m in enumerate(motions) if i not in why],
            [motions[i] for i in sorted(why)],
            [f"{motions[i].name} ({'; '.join(why[i])})" for i in sorted(why)])


def case_frames(n_frames: int, case: int, stride: int = 1) -> np.ndarray:
    """0-based frame indices of a take that are rows of ``case`` (case 4 strided)."""
    if case < 4:
        return np.array([case - 1]) if n_frames >= case else np.zeros(0, dtype=np.int64)
    return np.arange(3, n_frames, max(int(stride), 1))


@dataclass(frozen=True)
class Augmentation:
    """Perturbed copies of the takes that teach the t > 3 predictors to return to the data.

    An autoregressive model only ever sees histories that lie on the training takes; once its
    own samples stray, it predicts from places it never saw (and freezes or drifts). Each copy
    adds a slowly varying perturbation delta(t) (Gaussian noise smoothed over ``smooth_s``
    seconds, ``alpha`` times each config entry's standard deviation) to a take's configs,
    rebuilds the dynamic features from the perturbed poses, and asks the model for the true
    frame plus a fraction ``1 - 1/(tau_s fps)`` of the perturbation: a stray state decays back to
    the take with time constant ``tau_s``, without a jump.
    """

    copies: int = 0
    alpha: float = 0.1
    tau_s: float = 0.25
    smooth_s: float = 0.25
    seed: int = 0


def perturbed_takes(ts: TrainingSet, aug: Augmentation
                    ) -> list[tuple[PreparedTake, np.ndarray]]:
    """The perturbed copies: (take with perturbed history, target config (F, Dc)) pairs."""
    if aug.copies <= 0:
        return []
    rng = np.random.default_rng(aug.seed)
    sd = np.concatenate([t.config for t in ts.takes]).std(0) * ts.modelled
    lam = 1.0 - 1.0 / max(aug.tau_s * ts.fps, 1.0)
    out = []
    for take in ts.takes:
        for _ in range(aug.copies):
            f = take.n_frames
            noise = ft.smooth(rng.standard_normal((f, sd.size)), aug.smooth_s * ts.fps)
            noise /= max(float(noise.std()), 1e-12)
            delta = aug.alpha * sd * noise
            cfg = take.config + delta
            dyn = ft.dynamic_features(ts.skeleton, cfg, ts.fps, ts.reference)
            target = take.config.copy()
            target[1:] += lam * delta[:-1]
            out.append((PreparedTake(take.name, cfg, dyn), target))
    return out


def unit_rows(ts: TrainingSet, layout: ft.UnitLayout, case: int, stride: int = 1,
              takes: Sequence[PreparedTake] | None = None,
              augmented: Sequence[tuple[PreparedTake, np.ndarray]] = ()
              ) -> tuple[np.ndarray, np.ndarray]:
    """Rows X (N, D) and targets Y (N, P) of ``layout``'s unit in ``case`` over the takes
    (plus, for case 4, the ``augmented`` copies)."""
    idx = ft.unit_index(layout, case, ts.skeleton.n_joints, ts.keep)
    out = ts.unit_outputs(layout.unit)
    xs, ys = [], []
    pairs = [(tk, tk.config) for tk in (ts.takes if takes is None else takes)]
    if case == 4:
        pairs += list(augmented)
    for take, target in pairs:
        t = case_frames(take.n_frames, case, stride)
        v = ft.stack_history(take.config, take.dynamic, t)
        xs.append(v[:, idx])
        ys.append(target[t][:, out])
    return np.concatenate(xs), np.concatenate(ys)


def joint_rows(motions: Sequence[Motion], joint: str, case: int = 4, stride: int = 1,
               **prepare_kw: object) -> tuple[np.ndarray, np.ndarray]:
    """Convenience: rows (X, Y) of one named joint (or ``"root"`` for the root unit)."""
    ts = prepare(motions, **prepare_kw)  # type: ignore[arg-type]
    j = 0 if joint == "root" else ts.skeleton.index(joint)
    for layout in ts.layouts:
        if layout.unit == j:
            return unit_rows(ts, layout, case, stride)
    raise VarimoError(f"joint {joint!r} is not modelled: all its DOFs are held constant")
