"""Fuzzing the readers and the model loader (issue 17) on mutated real files.

    python benchmarks/fuzz.py [--cases 6000] [--seed 0] [--mocap ../shared/mocap] [--jobs 2]

Each case takes one real file (a CMU BVH take, a CMU or HDM05 AMC take read with its ASF, an
ASF, or the bundled model), applies one to six random edits (one in half the cases: lines
deleted, duplicated or swapped; a number replaced by a hostile one; bytes inserted, overwritten
or cut; for the model also header values and array entries replaced), writes it to a scratch
folder and reads it in a worker process with a 2 GB address-space cap and a 10-s alarm:
``read_bvh`` / ``read_amc`` / ``read_asf``, or ``load`` and ``sample(1, 5)`` for a model.
Outcomes: ``ok`` (all arrays finite), ``refused`` (a ``VarimoError``, the project's own error),
``crash`` (any other exception), ``hang`` (the alarm), ``memory`` (``MemoryError``), ``nan`` (a
result with a non-finite value). Prints a table by input kind and writes
``benchmarks/results/fuzz.json`` (counts and the first crashes' messages). The same seed gives
the same cases.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import signal
import tempfile
from collections import Counter
from multiprocessing import Pool
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
HOSTILE = ["1e308", "-1e308", "nan", "inf", "-1", "0", "1e-310", "99999999999999999999", "\xb2",
           "", "x", "1" * 400, "-0", "1e400"]
OUTCOMES = ("ok", "refused", "crash", "hang", "memory", "nan")


def _edits(rng: np.random.Generator) -> int:
    """How many edits a case gets: one half of the time, at most six."""
    return int(min(6, rng.geometric(0.5)))


def _mutate_text(data: bytes, rng: np.random.Generator) -> bytes:
    lines = data.split(b"\n")
    for _ in range(_edits(rng)):
        op = int(rng.integers(0, 6))
        i = int(rng.integers(0, max(1, len(lines))))
        if op == 0 and len(lines) > 1:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[i % len(lines)])
        elif op == 2 and len(lines) > 1:
            j = int(rng.integers(0, len(lines)))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == 3:
            words = lines[i % len(lines)].split(b" ")
            k = int(rng.integers(0, len(words)))
            words[k] = HOSTILE[int(rng.integers(0, len(HOSTILE)))].encode("latin-1")
            lines[i % len(lines)] = b" ".join(words)
        else:
            flat = bytearray(b"\n".join(lines))
            at = int(rng.integers(0, max(1, len(flat))))
            if op == 4:
                flat[at:at] = bytes(rng.integers(0, 256, int(rng.integers(1, 9)), dtype=np.uint8))
            else:
                del flat[at:at + int(rng.integers(1, 200))]
            lines = bytes(flat).split(b"\n")
    return b"\n".join(lines)


def _mutate_model(src: Path, dst: Path, rng: np.random.Generator) -> None:
    from varimo.runtime.model_file import read_model_file

    if rng.random() < 0.3:  # raw bytes of the archive
        data = bytearray(src.read_bytes())
        for _ in range(_edits(rng)):
            at = int(rng.integers(0, len(data)))
            data[at] = int(rng.integers(0, 256))
        dst.write_bytes(bytes(data))
        return
    header, arrays = read_model_file(src)
    for _ in range(_edits(rng)):
        if rng.random() < 0.5:
            keys = [k for k, v in header.items() if not isinstance(v, (dict, list))] or ["fps"]
            value = [float("inf"), float("nan"), -1, 0, 1e308, "x", None, [5], {}][
                int(rng.integers(0, 9))]
            header[keys[int(rng.integers(0, len(keys)))]] = value
        else:
            name = sorted(arrays)[int(rng.integers(0, len(arrays)))]
            a = np.array(arrays[name])
            if a.size and a.dtype.kind == "f":
                a.flat[int(rng.integers(0, a.size))] = [np.nan, np.inf, 1e308, 0.0][
                    int(rng.integers(0, 4))]
            elif a.size and a.dtype.kind == "i":
                a.flat[int(rng.integers(0, a.size))] = -1
            elif a.size:  # unsigned or bytes: the largest value
                a.flat[int(rng.integers(0, a.size))] = np.iinfo(a.dtype).max if (
                    a.dtype.kind == "u") else a.flat[0]
            arrays[name] = a
    # written by hand: the project's writer refuses a NaN or infinite header value
    text = json.dumps(header, allow_nan=True).encode()
    with dst.open("wb") as f:
        np.savez(f, **{"header.json": np.frombuffer(text, np.uint8)}, **arrays)


def _finite(*arrays) -> bool:
    return all(np.isfinite(np.asarray(a, dtype=float)).all() for a in arrays)


def _run(case: tuple[str, str, str | None]) -> tuple[str, str, str]:
    """(kind, outcome, message) of reading one mutated file, in a worker."""
    from varimo.formats import read_amc, read_asf, read_bvh
    from varimo.runtime import load
    from varimo.runtime.errors import VarimoError

    kind, path, asf = case
    signal.alarm(10)
    try:
        if kind == "bvh":
            m = read_bvh(path)
            ok = _finite(m.rotations, m.root_translation)
        elif kind == "amc":
            m = read_amc(path, asf=asf)
            ok = _finite(m.rotations, m.root_translation)
        elif kind == "asf":
            s = read_asf(path)
            ok = _finite(s.offsets)
        else:
            v = load(path).sample(1, 5, seed=0)
            ok = _finite(v.rotations, v.root_translation)
        return kind, "ok" if ok else "nan", ""
    except VarimoError:
        return kind, "refused", ""
    except MemoryError:
        return kind, "memory", ""
    except TimeoutError:
        return kind, "hang", ""
    except Exception as exc:  # what the fuzz is for: anything else is a crash
        return kind, "crash", f"{type(exc).__name__}: {str(exc)[:200]}"
    finally:
        signal.alarm(0)


def _alarm(signum, frame):
    raise TimeoutError


def _worker_init() -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import varimo.formats  # noqa: F401  (imported before the cap: imports map libraries)
    import varimo.runtime  # noqa: F401

    signal.signal(signal.SIGALRM, _alarm)
    cap = 2 * 1024 ** 3
    resource.setrlimit(resource.RLIMIT_AS, (cap, cap))


def _sources(mocap: Path) -> list[tuple[str, Path, Path | None]]:
    out: list[tuple[str, Path, Path | None]] = []
    for p in sorted((mocap / "cmu-daz-bvh" / "07").glob("*.bvh"))[:4]:
        out.append(("bvh", p, None))
    for p in sorted((mocap / "cmu-asfamc").glob("*.amc"))[:2]:
        out.append(("amc", p, mocap / "cmu-asfamc" / "07-walk.asf"))
    for p in sorted((mocap / "hdm05" / "squat1Reps").glob("HDM_bd_*.amc"))[:2]:
        out.append(("amc", p, mocap / "hdm05" / "HDM_bd.asf"))
    out += [("asf", mocap / "cmu-asfamc" / "07-walk.asf", None),
            ("asf", mocap / "hdm05" / "HDM_bd.asf", None),
            ("model", REPO / "samples" / "cmu07_walk.npz", None)]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=6000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--mocap", default=str(REPO.parent / "shared" / "mocap"))
    ap.add_argument("--out", default=str(REPO / "benchmarks" / "results" / "fuzz.json"))
    args = ap.parse_args()
    sources = _sources(Path(args.mocap))
    rng = np.random.default_rng(args.seed)
    counts: dict[str, Counter] = {}
    crashes: list[str] = []
    with tempfile.TemporaryDirectory() as tmp, Pool(args.jobs, _worker_init,
                                                    maxtasksperchild=200) as pool:
        cases = []
        for i in range(args.cases):
            kind, src, asf = sources[int(rng.integers(0, len(sources)))]
            dst = Path(tmp) / f"case_{i:05d}{src.suffix}"
            if kind == "model":
                _mutate_model(src, dst, rng)
            else:
                dst.write_bytes(_mutate_text(src.read_bytes(), rng))
            cases.append((kind, str(dst), None if asf is None else str(asf)))
        for kind, outcome, msg in pool.imap_unordered(_run, cases, chunksize=8):
            counts.setdefault(kind, Counter())[outcome] += 1
            if msg and len(crashes) < 50:
                crashes.append(f"{kind}: {msg}")
    print(f"{'input':<8}" + "".join(f"{o:>9}" for o in OUTCOMES) + f"{'cases':>8}")
    for kind in sorted(counts):
        c = counts[kind]
        print(f"{kind:<8}" + "".join(f"{c[o]:>9}" for o in OUTCOMES) + f"{sum(c.values()):>8}")
    total = sum(counts.values(), Counter())
    print(f"{'all':<8}" + "".join(f"{total[o]:>9}" for o in OUTCOMES) + f"{sum(total.values()):>8}")
    for line in crashes[:10]:
        print("  crash:", line)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"cases": args.cases, "seed": args.seed, "counts": {
        k: dict(v) for k, v in counts.items()}, "crashes": crashes}, indent=1) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
