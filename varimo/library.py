"""A baked variant library in shards: what ``varimo bake`` writes, resumably, on any pool.

The agents of a bake are split into shards of ``shard_size`` consecutive variants. Each shard is
a task (``varimo.cluster``) that samples its variants (variant v is agent v of
``clips.sample(seed=SEED)``, so a variant is the same whatever the sharding) and writes their
files, each to a temporary name renamed when complete (``runtime.atomic``):

- ``bvh``: one ``variant_<v>.bvh`` per variant;
- ``usd``/``usda``/``usdc``, ``glb``/``gltf``, ``npz``: one crowd file per shard,
  ``crowd_<k>.<suffix>``, its variants at their places on the library's grid (``npz`` is the
  clip file, ``formats.clips_npz``).

``library.json`` (the manifest) records the settings and, per shard, its variants and its
files' sizes and SHA-256; while the bake runs, ``library.journal`` holds the same, one line per
finished shard (appended as each finishes; the manifest describes the library only when no
journal is beside it). A rerun with
the same settings skips every shard whose files are all there with their recorded sizes and
hashes and redoes the others; a shard killed half-way left at most a temporary file, which is
removed. A bake with other settings replaces the library: it starts afresh, and the old
library's files that the new one does not overwrite are removed once it is complete.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from varimo.cluster import Pool
from varimo.runtime.atomic import TEMP_GLOB, write_text
from varimo.runtime.errors import VarimoError

__all__ = ["JOURNAL", "MANIFEST", "SUFFIXES", "BakeSpec", "bake_library", "bake_shard",
           "file_digest"]

MANIFEST = "library.json"
#: the shards finished so far, one JSON line each, while a bake runs
JOURNAL = "library.journal"
#: --format value -> file suffix
SUFFIXES = {"bvh": ".bvh", "usd": ".usd", "usda": ".usda", "usdc": ".usdc", "glb": ".glb",
            "gltf": ".gltf", "npz": ".npz"}


@dataclass(frozen=True)
class BakeSpec:
    """The settings of one bake (all in the manifest; a rerun must give the same)."""

    model: str
    model_sha256: str
    agents: int
    frames: int
    seed: int = 0
    variation: float = 1.0
    formats: tuple[str, ...] = ("bvh", "usd", "glb")
    shard_size: int = 64
    raw: bool = False
    loop: bool = False
    spacing: float | None = None

    def shards(self) -> list[tuple[int, int, int]]:
        """(shard index, first variant, variant count) of every shard."""
        return [(k, a, min(self.shard_size, self.agents - a))
                for k, a in enumerate(range(0, self.agents, self.shard_size))]

    def settings(self) -> dict[str, Any]:
        d = asdict(self)
        d["formats"] = list(self.formats)
        return d

    def variant_name(self, v: int) -> str:
        return f"variant_{v:0{max(3, len(str(self.agents - 1)))}d}"

    def crowd_name(self, k: int) -> str:
        """The stem of shard k's crowd files."""
        return f"crowd_{k:0{max(3, len(str(len(self.shards()) - 1)))}d}"


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


_MODELS: dict[tuple[str, str], Any] = {}


def _model(spec: BakeSpec):
    """The bake's model, loaded once per worker process (checked against the hash the client
    read, so every worker bakes the same model)."""
    from varimo.runtime.model import load

    key = (spec.model, spec.model_sha256)
    if key not in _MODELS:
        if file_digest(Path(spec.model)) != spec.model_sha256:
            raise VarimoError(f"{spec.model} changed during the bake (its SHA-256 differs)")
        _MODELS.clear()
        _MODELS[key] = load(spec.model)
    return _MODELS[key]


def bake_shard(job: tuple[BakeSpec, str], shard: tuple[int, int, int]) -> dict[str, Any]:
    """Sample and write one shard (a task of ``bake_library``); returns its manifest entry."""
    from varimo.blas import blas_threads
    from varimo.runtime.clips import sample

    spec, folder = job
    out = Path(folder)
    k, first, count = shard
    model = _model(spec)
    sampled = spec.frames
    if spec.loop:
        from varimo.runtime.looping import source_frames

        sampled = source_frames(spec.frames, model.fps)  # a loop is cut from a longer variant
    with blas_threads(1):
        v = sample(model, count, sampled, seed=spec.seed, variation=spec.variation,
                   first_agent=first, smooth=not spec.raw, feet=not spec.raw)
    motions = [replace(m, name=spec.variant_name(first + i))
               for i, m in enumerate(v.motions())]
    cuts = []
    if spec.loop:
        from varimo.runtime.looping import make_loop

        looped = [make_loop(m, spec.frames) for m in motions]
        motions = [m for m, _ in looped]
        cuts = [{"variant": m.name, "frames": m.n_frames, "start": c.start, "stop": c.stop,
                 "displacement_m": m.meta["loop"]["displacement"]} for m, c in looped]
    files = _write_shard(spec, out, k, first, motions)
    return {"shard": k, "first": first, "count": count, "loops": cuts,
            "files": [{"name": p.name, "bytes": p.stat().st_size, "sha256": file_digest(p)}
                      for p in files]}


def _write_shard(spec: BakeSpec, out: Path, k: int, first: int, motions: list) -> list[Path]:
    files: list[Path] = []
    if "bvh" in spec.formats:
        from varimo.formats import write_bvh

        files += [write_bvh(m, out / f"{m.name}.bvh") for m in motions]
    offsets = _grid(spec, first, len(motions))
    for fmt in spec.formats:
        path = out / f"{spec.crowd_name(k)}{SUFFIXES[fmt]}"
        if fmt in ("usd", "usda", "usdc"):
            from varimo.exporters.usd import write_usd

            files.append(write_usd(motions, path, offsets=offsets, crowd=True))
        elif fmt in ("glb", "gltf"):
            from varimo.exporters.gltf import write_gltf

            files.append(write_gltf(motions, path, offsets=offsets))
        elif fmt == "npz":
            from varimo.formats.clips_npz import write_clips

            files.append(write_clips(path, motions[0].skeleton, motions[0].fps,
                                     np.stack([m.root_translation for m in motions]),
                                     np.stack([m.rotations for m in motions]), first))
    return files


def _grid(spec: BakeSpec, first: int, count: int) -> np.ndarray | None:
    """Ground offsets (count, 3) of variants first.. on the whole library's square grid (None:
    the exporters' own spacing), so shards placed together do not overlap."""
    if spec.spacing is None:
        return None
    side = int(np.ceil(np.sqrt(spec.agents)))
    idx = np.arange(first, first + count)
    return np.stack([(idx % side) * spec.spacing, np.zeros(count),
                     (idx // side) * spec.spacing], axis=-1)


def _complete(out: Path, entry: dict[str, Any]) -> bool:
    """Whether every file of a manifest entry is there with its recorded size and hash."""
    for f in entry.get("files", []):
        p = out / f["name"]
        if not p.is_file() or p.stat().st_size != f["bytes"] or file_digest(p) != f["sha256"]:
            return False
    return bool(entry.get("files"))


def _read_json_lines(path: Path) -> list[dict[str, Any]]:
    """The complete lines of a journal (a line cut short by a kill is dropped)."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            break  # only the last line can be cut short: what follows was never written
    return out


def _previous(out: Path, spec: BakeSpec) -> tuple[dict[int, dict[str, Any]], list[str], str]:
    """What earlier runs left in ``out`` (manifest and journal): the finished shards of this
    bake, the files of another bake's library that this one replaces, and a line saying so."""
    shards: dict[int, dict[str, Any]] = {}
    stale: set[str] = set()
    other = ""
    for path in (out / MANIFEST, out / JOURNAL):
        if not path.exists():
            continue
        try:
            if path.name == MANIFEST:
                head = json.loads(path.read_text(encoding="utf-8"))
                entries = head.get("shards", [])
            else:
                head, *entries = _read_json_lines(path) or [{}]
            settings = head.get("settings")
            stale.update(str(f) for f in head.get("stale", []))
            found = {int(e["shard"]): e for e in entries}
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise VarimoError(f"{path}: not a readable library manifest ({exc}); bake into a "
                              "new folder or remove it") from exc
        if settings == spec.settings():
            shards.update(found)
        else:
            stale.update(str(f["name"]) for e in found.values() for f in e.get("files", []))
            other = ", ".join(sorted(k for k, v in spec.settings().items()
                                     if not isinstance(settings, dict) or settings.get(k) != v))
    note = f"replacing the library in {out} (baked with other {other})" if other else ""
    return shards, sorted(stale), note


def _write_manifest(out: Path, spec: BakeSpec, model_fps: float, done: dict[int, dict]) -> None:
    shards = [done[k] for k in sorted(done)]
    info = {"model": spec.model, "seed": spec.seed, "variation": spec.variation,
            "fps": model_fps, "frames": spec.frames, "agents": spec.agents,
            "postprocessed": not spec.raw, "complete": len(done) == len(spec.shards()),
            "settings": spec.settings(),
            "files": [f["name"] for s in shards for f in s["files"]],
            "shards": shards}
    if spec.loop:
        info["loops"] = [c for s in shards for c in s["loops"]]
    write_text(out / MANIFEST, json.dumps(info, indent=1))


def bake_library(spec: BakeSpec, out: Path, pool: Pool, model_fps: float,
                 done_shard: Callable[[int], None] | None = None) -> tuple[int, int]:
    """Bake ``spec`` into folder ``out`` on ``pool``, skipping the shards an earlier run of
    the same bake finished; a library of another bake there is replaced (its files that this
    one does not overwrite are removed at the end). Returns (shards baked now, shards
    skipped).

    While it runs, each finished shard is one line appended to ``JOURNAL`` (constant work per
    shard, where rewriting the manifest would grow with the library); the manifest is written
    at the end and the journal removed."""
    out.mkdir(parents=True, exist_ok=True)
    old, stale, note = _previous(out, spec)
    if note:
        print(f"varimo bake: {note}", file=sys.stderr)
    done = {k: e for k, e in old.items() if _complete(out, e)}
    for tmp in out.glob(TEMP_GLOB):  # what a killed writer left; no writer runs here now
        tmp.unlink(missing_ok=True)
    journal = out / JOURNAL
    write_text(journal, "".join(json.dumps(e) + "\n" for e in (
        {"settings": spec.settings(), "stale": stale}, *(done[k] for k in sorted(done)))))
    todo = [s for s in spec.shards() if s[0] not in done]
    skipped = len(spec.shards()) - len(todo)
    labels = [f"shard {k} (variants {a}-{a + n - 1})" for k, a, n in todo]
    with open(journal, "a", encoding="utf-8") as log:
        for _, entry in pool.map(bake_shard, todo, (spec, str(out)), labels):
            done[entry["shard"]] = entry
            log.write(json.dumps(entry) + "\n")
            log.flush()  # a rerun after a kill keeps this shard
            if done_shard is not None:
                done_shard(entry["count"])
    # a worker killed mid-shard leaves its temporary file; its shard was rerun elsewhere and
    # every shard is now done, so no writer of this bake runs any more
    for tmp in out.glob(TEMP_GLOB):
        tmp.unlink(missing_ok=True)
    ours = {f["name"] for e in done.values() for f in e["files"]}
    for name in stale:
        if name not in ours and Path(name).name == name:  # a bare name: inside ``out`` only
            (out / name).unlink(missing_ok=True)
    _write_manifest(out, spec, model_fps, done)
    journal.unlink()
    return len(todo), skipped
