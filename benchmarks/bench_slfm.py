"""Benchmark: SLFM vs independent GPs vs GPy's LCM on real joints (paper Section 5).

Rows are the t > 3 case of equation (2) (``varimo.trainer.dataset``) for the right elbow
(``rForeArm``) and right knee (``rShin``) of the CMU subject 07 walks; two takes are held out.
Training rows are strided so that GPy's exact LCM fits in reasonable time. Every model sees the
same standardised rows (the SLFM's own standardisation), so likelihoods are comparable.

Reported per joint and model: held-out negative log predictive density per row (joint over the 3
DOFs, full 3x3 predictive covariance with noise, nats, in radians), held-out RMSE (radians), the
training log marginal likelihood (standardised units) and fit time, all in one process. GPy's
predictions are computed from its fitted hyperparameters with our exact predictor, which is
checked against GPy's own ``predict`` on a few rows. Prints a table and writes
``benchmarks/results/bench_slfm.json``.

Run: ``python benchmarks/bench_slfm.py [--stride 12] [--gpy-restarts 3] [--no-gpy]``
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import warnings
from pathlib import Path

import numpy as np

try:
    from threadpoolctl import threadpool_limits
except ImportError:  # without it GPy keeps the BLAS default thread count (say so in the JSON)
    import contextlib

    def threadpool_limits(**_kw):  # type: ignore[no-redef]
        return contextlib.nullcontext()

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the GPy peer lives in tests/
from tests.gpy_peer import gpy_lcm_model  # noqa: E402
from varimo.trainer import SLFM  # noqa: E402
from varimo.trainer import dataset as ds  # noqa: E402
from varimo.trainer.exact_slfm import exact_lml, exact_predict
from varimo.trainer.takes import load_take

ROOT = Path(__file__).resolve().parents[1]
MOCAP = Path(os.environ.get("VARIMO_MOCAP", ROOT.parent / "shared" / "mocap"))
JOINTS = {"right elbow": "rForeArm", "right knee": "rShin"}
HELD_OUT = ("07_06", "07_10")


def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def nlpd(Y: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> float:
    """Mean over rows of -log N(y | mean, cov) with cov (N, P, P)."""
    L = np.linalg.cholesky(cov)
    r = np.linalg.solve(L, (Y - mean)[..., None])[..., 0]
    logdet = 2.0 * np.log(np.diagonal(L, 0, 1, 2)).sum(1)
    P = Y.shape[1]
    return float(np.mean(0.5 * (r * r).sum(1) + 0.5 * logdet + 0.5 * P * np.log(2 * np.pi)))


def load(stride: int, test_stride: int):
    files = sorted((MOCAP / "cmu-daz-bvh" / "07").glob("07_*.bvh"))
    if not files:
        sys.exit(f"no CMU 07 takes under {MOCAP}; set VARIMO_MOCAP")
    ts = ds.prepare([load_take(f) for f in files])
    train = [t for t in ts.takes if t.name not in HELD_OUT]
    test = [t for t in ts.takes if t.name in HELD_OUT]
    rows = {}
    for label, joint in JOINTS.items():
        j = ts.skeleton.index(joint)
        layout = next(lay for lay in ts.layouts if lay.unit == j)
        Xtr, Ytr = ds.unit_rows(ts, layout, 4, stride, takes=train)
        Xall, Yall = ds.unit_rows(ts, layout, 4, 1, takes=train)
        Xte, Yte = ds.unit_rows(ts, layout, 4, test_stride, takes=test)
        rows[label] = (joint, Xtr, Ytr, Xall, Yall, Xte, Yte)
    return rows, [t.name for t in train]


def gpy_lcm(Xs, Ys, restarts: int, seed: int):
    """GPy LCM: L = P rank-1 coregionalised RBF-ARD kernels (variance 1, kappa 0: exactly the
    SLFM) with per-output Gaussian noise, left free as GPy does, optimised with restarts."""
    P = Ys.shape[1]
    m = gpy_lcm_model(Xs, Ys)
    np.random.seed(seed)  # noqa: NPY002 - GPy randomises restarts with the legacy global RNG
    t = time.perf_counter()
    # the same single BLAS thread as SLFM.fit (multithreaded OpenBLAS on 2 shared cores measured
    # 10-70x slower, which would flatter our speedup)
    with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
        warnings.simplefilter("ignore")
        m.optimize_restarts(num_restarts=restarts, verbose=False, robust=True)
    took = time.perf_counter() - t
    W = np.hstack([getattr(m.sum, f"ICM{l}").B.W.values for l in range(P)])
    ell = np.stack([getattr(m.sum, f"ICM{l}").rbf.lengthscale.values for l in range(P)])
    noise = np.array([getattr(m.mixed_noise, f"Gaussian_noise_{p}").variance.values[0]
                      for p in range(P)])
    return m, W, ell, noise, took


def run(args) -> dict:
    rows, train_names = load(args.stride, args.test_stride)
    out = {"held_out": list(HELD_OUT), "train_takes": train_names, "stride": args.stride,
           "test_stride": args.test_stride, "joints": {}}
    for label, (joint, Xtr, Ytr, Xall, Yall, Xte, Yte) in rows.items():
        if label not in args.joints:
            continue
        res = {"joint": joint, "n_train": int(len(Xtr)), "n_train_all": int(len(Xall)),
               "n_test": int(len(Xte)), "D": int(Xtr.shape[1]),
               "dof_correlation": np.corrcoef(Ytr.T).round(3).tolist(), "models": {}}

        def record(name, model, took, Xte=Xte, Yte=Yte, res=res):
            mean, cov = model.predict(Xte, return_cov=True)
            res["models"][name] = {
                "fit_s": round(took, 3), "nlpd": nlpd(Yte, mean, cov),
                "rmse": float(np.sqrt(np.mean((mean - Yte) ** 2))),
                "lml_std": float(model.optimizer_result_.fun * -1),
                "sparse": bool(model.sparse_), "best_start_nfev": int(model.optimizer_result_.nfev),
                "noise_rel": (model.noise_ / model.y_scale_ ** 2).tolist()}

        specs = [("SLFM", dict(sparse=False)),
                 (f"SLFM sparse M={args.inducing}", dict(sparse=True)),
                 ("independent GPs", dict(independent=True, sparse=False))]
        for name, kw in specs:
            t = time.perf_counter()
            m = SLFM(n_restarts=args.restarts, n_inducing=args.inducing, random_state=0,
                     **kw).fit(Xtr, Ytr)
            record(name, m, time.perf_counter() - t)
            log(f"{label}: {name} ({'sparse' if m.sparse_ else 'exact'}) fitted in "
                f"{res['models'][name]['fit_s']} s, NLPD {res['models'][name]['nlpd']:.3f}")
            if name == "SLFM":
                ours = m
        t = time.perf_counter()
        sp = SLFM(sparse=True, n_inducing=args.inducing, n_restarts=0,
                  random_state=0).fit(Xall, Yall)
        record(f"SLFM sparse, all {len(Xall)} rows, M={args.inducing}", sp,
               time.perf_counter() - t)
        log(f"{label}: sparse on all rows fitted")
        if not args.no_gpy:
            Xs = (Xtr - ours.x_mean_) / ours.x_scale_
            Ys = (Ytr - ours.y_mean_) / ours.y_scale_
            gm, W, ell, noise, took = gpy_lcm(Xs, Ys, args.gpy_restarts, 0)
            ours_check = exact_lml(Xs, Ys, W, ell, noise, grad=False).value
            Xq = (Xte - ours.x_mean_) / ours.x_scale_
            with threadpool_limits(limits=1, user_api="blas"):
                mean, cov = exact_predict(Xs, Ys, W, ell, noise, Xq)
            mean = ours.y_mean_ + mean * ours.y_scale_
            cov = cov * np.outer(ours.y_scale_, ours.y_scale_) + np.diag(noise * ours.y_scale_ ** 2)
            # GPy's own predictive mean on 3 rows, to show the reimplementation is GPy's model
            idx = np.repeat(np.arange(3), Ys.shape[1])
            Xg = np.hstack([Xq[idx], np.tile(np.arange(Ys.shape[1]), 3)[:, None]])
            mg, _ = gm.predict_noiseless(Xg, Y_metadata={"output_index": Xg[:, -1:].astype(int)})
            check = float(np.abs(ours.y_mean_ + mg.reshape(3, -1) * ours.y_scale_ - mean[:3]).max())
            res["models"]["GPy LCM"] = {
                "fit_s": round(took, 3), "nlpd": nlpd(Yte, mean, cov),
                "rmse": float(np.sqrt(np.mean((mean - Yte) ** 2))),
                "lml_std": float(gm.log_likelihood()), "lml_std_ours_at_gpy_params": ours_check,
                "noise_rel": noise.tolist(), "predict_check_max_abs": check}
            res["speedup_vs_gpy"] = round(took / res["models"]["SLFM"]["fit_s"], 2)
            log(f"{label}: GPy fitted in {took:.1f} s")
        out["joints"][label] = res
        print(f"\n{label} ({joint}): {len(Xtr)} training rows (stride {args.stride}) of "
              f"{len(Xall)}, {len(Xte)} held-out rows, D = {Xtr.shape[1]}")
        print(f"  {'model':42s} {'fit s':>8s} {'NLPD':>9s} {'RMSE rad':>9s} {'train LML':>10s}")
        for name, r in res["models"].items():
            print(f"  {name:42s} {r['fit_s']:8.2f} {r['nlpd']:9.3f} {r['rmse']:9.5f} "
                  f"{r['lml_std']:10.2f}")
    out["machine"] = {"python": platform.python_version(), "numpy": np.__version__,
                      "cpus": os.cpu_count()}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--stride", type=int, default=12, help="training row stride (GPy size)")
    ap.add_argument("--test-stride", type=int, default=4)
    ap.add_argument("--restarts", type=int, default=2, help="SLFM random restarts")
    ap.add_argument("--joints", nargs="*", default=list(JOINTS), choices=list(JOINTS))
    ap.add_argument("--gpy-restarts", type=int, default=3)
    ap.add_argument("--inducing", type=int, default=100)
    ap.add_argument("--no-gpy", action="store_true")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "bench_slfm.json")
    args = ap.parse_args()
    out = run(args)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
