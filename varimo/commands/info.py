"""``varimo info``: what a take, a skeleton or a trained model file holds, in words.

Examples::

    varimo info 07_01.bvh                    # skeleton tree, frames, fps, partitions
    varimo info 07_01.amc                    # the ASF is found beside the take (or --asf)
    varimo info 07-walk.asf                  # a skeleton alone
    varimo info walk.npz                     # a trained model: header, fits, provenance
    varimo info odd.bvh --partitions map.json

For a take it prints the skeleton (joints as a tree with their parents and channels, units),
the frame count, fps, duration, the synthetic lead frames dropped, and the five partitions of
the paper's Figure 1 with each joint's ancestor set A_i (section 4.1).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from varimo.cli_args import add_take_args, command_parser

MODEL_SUFFIXES = (".npz",)


def register(subparsers) -> None:
    p = command_parser(subparsers, "info", __doc__,
                       "describe a BVH/AMC take, an ASF skeleton or a model file")
    p.add_argument("file", type=Path, help="a .bvh or .amc take, an .asf skeleton or a .npz model")
    add_take_args(p, "--amc-fps", "; for a BVH it overrides the file's Frame Time")
    p.add_argument("--partitions", type=Path, default=None, metavar="MAP.json",
                   help="explicit partition mapping {partition: [joint names]} instead of the "
                        "automatic one")
    p.add_argument("--keep-lead", action="store_true",
                   help="keep a synthetic T-pose lead instead of dropping it")
    p.set_defaults(func=run)


def _channels_text(chans) -> str:
    short = []
    for c in chans:
        c = str(c)
        if c.endswith("position"):
            short.append(c[0] + "pos")
        elif c.endswith("rotation"):
            short.append(c[0] + "rot")
        else:
            short.append(c)
    return " ".join(short) if short else "-"


def skeleton_lines(skeleton, partitions, channels=None) -> list[str]:
    """The joint tree: index, name indented by depth, parent, channels, partition, A_i."""
    names = skeleton.names
    depth = skeleton.depth()
    chans = channels if channels is not None else skeleton.channels
    width = max(len(n) + 2 * int(d) for n, d in zip(names, depth, strict=True)) + 2
    pw = max(len(n) for n in names) + 2
    ch_text = [_channels_text(chans[j]) if chans else "-" for j in range(len(names))]
    cw = max(len(c) for c in ch_text) + 2
    lines = [f"  {'#':>3}  {'joint':<{width}}{'parent':<{pw}}{'channels':<{cw}}"
             f"{'partition':<12}ancestors A_i"]
    for j, name in enumerate(names):
        par = int(skeleton.parents[j])
        ch = ch_text[j]
        anc = partitions.ancestors[j]
        anc_text = ", ".join(names[a] for a in anc) if anc else "{}"
        if partitions.label[j] == "root":
            anc_text = "(own predictor)"
        lines.append(f"  {j:>3}  {'  ' * int(depth[j]) + name:<{width}}"
                     f"{names[par] if par >= 0 else '-':<{pw}}{ch:<{cw}}"
                     f"{partitions.label[j]:<12}{anc_text}")
    return lines


def partition_lines(skeleton, partitions) -> list[str]:
    from varimo.runtime.partitions import PARTITIONS

    lines = []
    for part in PARTITIONS:
        members = partitions.members(part)
        names = ", ".join(skeleton.names[j] for j in members) or "(none)"
        lines.append(f"  {part:<11} {len(members):>2} joints: {names}")
    return lines


def _partitions(skeleton, args):
    from varimo.runtime.partitions import find_partitions, load_mapping

    if args.partitions is not None:
        return load_mapping(args.partitions, skeleton), f"from {args.partitions}"
    return find_partitions(skeleton), "found automatically"


def _skeleton_summary(skeleton, n_channels: int) -> str:
    return (f"{skeleton.n_joints} joints, {n_channels} channels, "
            f"{len(skeleton.end_site_parents)} end sites; unit {skeleton.source_unit} "
            f"({skeleton.meters_per_unit:g} m per unit), up axis {skeleton.up_axis}; "
            f"rest height {skeleton.height():.3f} m")


def describe_skeleton(path: Path, skeleton, args, channels=None) -> list[str]:
    parts, how = _partitions(skeleton, args)
    chans = channels if channels is not None else skeleton.channels
    n_ch = sum(len(c) for c in chans) if chans else 0
    out = [f"skeleton: {_skeleton_summary(skeleton, n_ch)}", "joints:"]
    out += skeleton_lines(skeleton, parts, chans)
    out += [f"partitions ({how}; the root has its own predictor):"]
    out += partition_lines(skeleton, parts)
    return out


def describe_take(path: Path, args) -> list[str]:
    from varimo.trainer.takes import load_take

    drop = False if args.keep_lead else "auto"
    motion = load_take(path, asf=args.asf, fps=args.amc_fps, unit=args.unit, drop_tpose=drop)
    meta = motion.meta
    skel = motion.skeleton
    kind = "BVH take" if path.suffix.lower() == ".bvh" else "AMC take"
    out = [f"{path}: {kind} '{motion.name}'"]
    channels = None
    if path.suffix.lower() == ".amc":
        from varimo.formats import parse_asf

        asf = parse_asf(meta.get("asf") or args.asf)
        channels = [tuple(asf.root_order)] + [tuple(b.dof) for b in asf.bones]
        out.append(f"skeleton file: {asf.path} (lengths x{asf.length_scale:g}, angles in "
                   f"{asf.angle_unit})")
        fps_from = meta.get("fps_from", "")
        rate = f"{motion.fps:g} fps" + (f" (from the {fps_from})" if fps_from else "")
    else:
        ft = meta.get("frame_time")
        rate = f"{motion.fps:g} fps" + (f" (Frame Time {ft:g} s)" if ft else "")
    dropped = int(meta.get("dropped_lead_frames", 0))
    n_file = motion.n_frames + dropped
    out.append(f"frames: {motion.n_frames} kept of {n_file} in the file; dropped {dropped} "
               f"synthetic lead frame(s){' (--keep-lead)' if args.keep_lead else ''}")
    out.append(f"rate: {rate}; duration {motion.duration:.3f} s")
    rt = motion.root_translation
    travel = float(np.linalg.norm(rt[-1, [0, 2]] - rt[0, [0, 2]]))
    out.append(f"root: starts at ({rt[0, 0]:.3f}, {rt[0, 1]:.3f}, {rt[0, 2]:.3f}) m, travels "
               f"{travel:.2f} m along the ground")
    out += describe_skeleton(path, skel, args, channels)
    return out


def describe_asf(path: Path, args) -> list[str]:
    from varimo.formats import parse_asf

    asf = parse_asf(path)
    channels = [tuple(asf.root_order)] + [tuple(b.dof) for b in asf.bones]
    out = [f"{path}: ASF skeleton (lengths x{asf.length_scale:g}, angles in {asf.angle_unit})"]
    return out + describe_skeleton(path, asf.skeleton, args, channels)


def group_dofs(dofs: list[str]) -> str:
    """``["a.x", "a.y", "b.z"]`` -> ``"a (x y), b (z)"``."""
    groups: dict[str, list[str]] = {}
    for d in dofs:
        joint, _, dof = str(d).rpartition(".")
        groups.setdefault(joint or dof, []).append(dof if joint else "")
    return ", ".join(f"{j} ({' '.join(x for x in v if x)})" if any(v) else j
                     for j, v in groups.items()) or "none"


def _fmt_options(options: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in options.items())


#: what formatting a malformed informational field raises (a wrong type or a missing key)
_MALFORMED = (TypeError, ValueError, KeyError, AttributeError, IndexError)


def _informational(title: str, build, *args) -> list[str]:
    """``build(*args)``'s lines, or one line saying the field is malformed: the load does not
    check informational fields (they change nothing a model does), so info must not trust
    them either."""
    try:
        return build(*args)
    except _MALFORMED as exc:
        why = " ".join(f"{type(exc).__name__}: {exc}".split())[:80]
        return [f"{title}: malformed in the file, not shown ({why})"]


def _features_lines(h: dict) -> list[str]:
    feats = h.get("features", {})
    return [f"features: root outputs {', '.join(map(str, feats.get('root_outputs', [])))}; "
            f"cases {feats.get('cases')}; context "
            f"{feats.get('context', feats.get('root_context'))}; history "
            f"{feats.get('history', '')}"]


def _num(v) -> float:
    """A JSON number, else TypeError (``float("nan")`` would accept the string "nan")."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TypeError(f"{v!r} is not a number")
    return float(v)


def _summary_row(model, u, k: int, row: dict) -> str:
    m = "exact" if not row.get("inducing") else str(int(_num(row["inducing"])))
    nl = row.get("nlpd")
    head = (f"{u.name:<12} {model.partitions[u.unit]:<11} {len(u.ancestors):>3} "
            f"{u.outputs.size:>2}") if k == 0 else " " * 30
    secs = row.get("seconds")
    case, rows, inputs = (int(_num(row[k])) for k in ("case", "rows", "inputs"))
    return (f"  {head} {case:>4} {rows:>6} {inputs:>4} {m:>5} {_num(row['lml']):>11.2f} "
            f"{'-' if secs is None else format(_num(secs), '.2f'):>6} "
            f"{'' if nl is None else format(_num(nl), '.3f'):>8}")


def _units_lines(model, h: dict) -> list[str]:
    summary = h.get("summary", [])
    if not isinstance(summary, list):
        raise TypeError(f"summary is a {type(summary).__name__}, not a list")
    by_unit: dict[str, list[dict]] = {}
    bad = 0
    for row in summary:
        if isinstance(row, dict) and isinstance(row.get("unit"), str):
            by_unit.setdefault(row["unit"], []).append(row)
        else:
            bad += 1
    out = [f"units: {len(model.units)} modelled (root first); one SLFM per unit and case of "
           "equation (2):",
           f"  {'unit':<12} {'partition':<11} {'A_i':>3} {'P':>2} {'case':>4} {'rows':>6} "
           f"{'D':>4} {'M':>5} {'log ML':>11} {'sec':>6} {'NLPD':>8}"]
    for u in model.units:
        for k, row in enumerate(by_unit.get(u.name, [])):
            try:
                out.append(_summary_row(model, u, k, row))
            except _MALFORMED:
                bad += 1
    if bad:
        out.append(f"  ({bad} summary row(s) malformed in the file, not shown)")
    total = sum(float(r.get("seconds") or 0.0) for rows in by_unit.values() for r in rows
                if isinstance(r.get("seconds"), (int, float)))
    out.append(f"fits: {len(summary)}" + (f", {total:.1f} s in total" if total else
                                          " (fit times are not stored in the file)"))
    return out


def _held_lines(h: dict) -> list[str]:
    held = h.get("held_dofs", [])
    if not isinstance(held, list):
        raise TypeError(f"held_dofs is a {type(held).__name__}, not a list")
    return [f"held DOFs ({len(held)}, at their training mean): {group_dofs(held)}"]


def _provenance_lines(h: dict) -> list[str]:
    prov = h.get("provenance", {})
    takes = prov.get("takes", [])
    out = [f"provenance: varimo {prov.get('varimo', '?')}; {len(takes)} training takes: "
           f"{', '.join(map(str, takes))}"]
    if prov.get("heldout"):
        out.append(f"  held out: {', '.join(map(str, prov['heldout']))}")
    if prov.get("left_out"):
        out.append(f"  left out as unlike the others: {', '.join(map(str, prov['left_out']))}")
    if prov.get("options"):
        out.append(f"  options: {_fmt_options(prov['options'])}")
    if prov.get("levelling"):
        out.append("  levelling:")
        out += [f"    {line}" for line in prov["levelling"]]
    return out


def describe_model(path: Path, args) -> list[str]:
    from varimo.runtime.model import load

    model = load(path)
    h = model.header
    skel = model.skeleton
    size = path.stat().st_size
    out = [f"{path}: varimo model (format {h.get('format')!r} version {h.get('version')}), "
           f"{size / 1e6:.2f} MB"]
    n_ch = sum(len(c) for c in skel.channels) if skel.channels else 0
    out.append(f"skeleton: {_skeleton_summary(skel, n_ch)}")
    out.append(f"root: {skel.names[0]}; fps {model.fps:g}")
    out += _informational("features", _features_lines, h)
    out += _informational("summary", _units_lines, model, h)
    first = [skel.names[u.unit] for u in model.units if 1 not in u.predictors]
    out.append(f"first frame: {', '.join(first) or 'none'} drawn from the training takes' "
               f"first-frame distribution ({model.first_index.size} entries)")
    out += _informational("held_dofs", _held_lines, h)
    feet = ", ".join(skel.names[f] for f in model.feet) or "none"
    out.append(f"feet: {feet}; contact below {model.contact_height:g} m and slower than "
               f"{model.contact_speed:g} m/s")
    out += _informational("provenance", _provenance_lines, h)
    return out


def run(args: argparse.Namespace) -> int:
    from varimo.runtime.errors import VarimoError

    path = Path(args.file)
    ext = path.suffix.lower()
    try:
        if not path.exists():
            raise FileNotFoundError(f"{path}: no such file")
        if not path.is_file():  # a folder, a FIFO, a device: never read (issue 17)
            raise VarimoError(f"{path}: not a regular file; expected a take, a skeleton or a "
                              "model file")
        if ext in MODEL_SUFFIXES:
            lines = describe_model(path, args)
        elif ext == ".asf":
            lines = describe_asf(path, args)
        elif ext in (".bvh", ".amc"):
            lines = describe_take(path, args)
        else:
            raise VarimoError(f"{path}: unknown file type {path.suffix!r}; varimo info reads "
                              ".bvh, .amc, .asf and .npz (model) files")
    except (ValueError, KeyError) as exc:
        if isinstance(exc, VarimoError):
            raise
        raise VarimoError(f"{path}: {exc}") from exc
    print("\n".join(lines))
    return 0
