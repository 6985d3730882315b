"""``SLFM``: the semiparametric latent factor model as a scikit-learn style estimator.

Paper Section 5: the distribution of one joint's DOFs y (P,) given the input features x (D,) of
equation (2) is modelled by f(x) = W u(x) + noise with L independent squared-exponential ARD latent
GPs (unit variance; scale lives in W), so the DOFs are correlated through W W^T-weighted kernels
(the full cross-covariance, of which the paper's equation (3) is the diagonal). Hyperparameters
(log length scales, W, log noise) maximise the log marginal likelihood (exact, ``exact_slfm``) or,
for many rows, Titsias' collapsed bound with M inducing inputs per latent (``sparse_slfm``) with
analytic gradients and L-BFGS-B, from a PCA start plus seeded random restarts.

Standardisation: X and Y are standardised inside the estimator (per-column mean and standard
deviation; a constant column gets scale 1). The mean function is the training mean of Y. Fitted
attributes are reported in the ORIGINAL units; ``log_marginal_likelihood_`` is the log density of
the original Y (minus its mean), i.e. includes the -N sum_p log(y_scale_p) Jacobian.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
from scipy.optimize import minimize

from varimo.blas import blas_threads
from varimo.runtime.errors import NumericalError
from varimo.runtime.predictor import FORMAT, SLFMPredictor

from .exact_slfm import exact_arrays, exact_lml, exact_predict
from .slfm_params import ParamLayout, initial_values, random_start
from .sparse_slfm import greedy_inducing, sparse_arrays, sparse_bound, sparse_predict

__all__ = ["SLFM", "IndependentGP"]

#: exact inference while N * P is at most this (or N <= n_inducing): an exact gradient grows
#: cubically with N P, a sparse one linearly in N; below this size exact is affordable and fits
#: held-out rows better than the sparse bound (benchmarks/bench_slfm.py has the timings)
EXACT_MAX_SIZE = 1200


def _check_2d(name: str, A, n_rows: int | None = None) -> np.ndarray:
    A = np.asarray(A, dtype=float)
    if A.ndim == 1 and name == "Y":
        A = A[:, None]
    if A.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array (N, {'P' if name == 'Y' else 'D'}); "
                         f"got shape {A.shape}")
    if n_rows is not None and A.shape[0] != n_rows:
        raise ValueError(f"X and Y must have the same number of rows; got X with {n_rows} rows "
                         f"and Y with {A.shape[0]}")
    bad = ~np.isfinite(A)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise ValueError(f"{name} has {int(bad.sum())} NaN/infinite entries (first at row {r}, "
                         f"column {c}: {A[r, c]})")
    return A


def _pass_on(caught: list) -> None:
    """Re-issue the warnings caught during a fit, the Cholesky jitter notices as one summary."""
    jit = [str(w.message) for w in caught if "jitter" in str(w.message)]
    for w in caught:
        if "jitter" not in str(w.message):
            warnings.warn(w.message, w.category, stacklevel=4)
    if jit:
        warnings.warn(f"{len(jit)} Cholesky factorisations during fit needed jitter; last: "
                      f"{jit[-1]}", RuntimeWarning, stacklevel=4)


class SLFM:
    """Semiparametric latent factor model; exact for small data, sparse variational for large.

    Args:
        n_latent: L, the number of latent GPs (default P).
        independent: W diagonal with L = P: one independent GP per output (the baseline and the
            paper's first attempt), same code.
        sparse: "auto" (sparse when N * P > ``EXACT_MAX_SIZE`` and N > ``n_inducing``), True or
            False.
        n_inducing: M inducing inputs per latent (sparse), chosen from the rows by greedy
            variance reduction (deterministic given ``random_state``).
        optimize_inducing: also optimise Z (analytic gradients); default False keeps Z fixed.
        noise_floor: lower bound of every output's noise variance relative to that output's
            variance (standardised units; a constant output uses its raw units). Keeps the
            likelihood from collapsing a noise to ~0 on nearly collinear outputs.
        n_restarts: random restarts after the deterministic PCA start.
        max_iter: L-BFGS-B iterations of the winning start.
        screen_iter: with restarts, iterations every start gets before only the best continues.
        random_state: seed of restarts and inducing-input selection.
        blas_threads: BLAS threads during fit/predict when ``threadpoolctl`` is installed (None:
            leave the BLAS alone). Default 1: the matrices of one gradient are small (L M or N P
            wide), where a threaded BLAS only adds synchronisation (``varimo.blas``).

    Attributes (after ``fit``): ``W_`` (P, L), ``lengthscales_`` (L, D), ``noise_`` (P,) in the
    original units, ``log_marginal_likelihood_`` (the bound when sparse), ``sparse_``,
    ``n_features_in_``, ``n_outputs_``, ``inducing_inputs_`` (L, M, D) when sparse.
    """

    def __init__(self, n_latent: int | None = None, *, independent: bool = False,
                 sparse: bool | str = "auto", n_inducing: int = 100,
                 optimize_inducing: bool = False, noise_floor: float = 1e-6,
                 n_restarts: int = 2, max_iter: int = 500, screen_iter: int = 60,
                 random_state: int | None = 0, blas_threads: int | None = 1) -> None:
        self.n_latent = n_latent
        self.independent = independent
        self.sparse = sparse
        self.n_inducing = n_inducing
        self.optimize_inducing = optimize_inducing
        self.noise_floor = noise_floor
        self.n_restarts = n_restarts
        self.max_iter = max_iter
        self.screen_iter = screen_iter
        self.random_state = random_state
        self.blas_threads = blas_threads

    def _threads(self):
        return blas_threads(self.blas_threads)

    # ------------------------------------------------------------------ fitting
    def _check_params(self, P: int) -> int:
        L = self.n_latent if self.n_latent is not None else P
        if not isinstance(L, (int, np.integer)) or L < 1:
            raise ValueError(f"n_latent must be a positive integer or None; got {self.n_latent!r}")
        if self.independent and L != P:
            raise ValueError(f"independent=True needs n_latent = P = {P} (or None); "
                             f"got n_latent={self.n_latent}")
        if self.sparse not in ("auto", True, False):
            raise ValueError(f"sparse must be 'auto', True or False; got {self.sparse!r}")
        if not (isinstance(self.n_inducing, (int, np.integer)) and self.n_inducing >= 1):
            raise ValueError(f"n_inducing must be a positive integer; got {self.n_inducing!r}")
        if not (0.0 < float(self.noise_floor) < 1.0):
            raise ValueError(f"noise_floor must be in (0, 1) (relative to the output variance); "
                             f"got {self.noise_floor!r}")
        if int(self.n_restarts) < 0 or int(self.max_iter) < 1 or int(self.screen_iter) < 1:
            raise ValueError(f"n_restarts must be >= 0, max_iter and screen_iter >= 1; got "
                             f"{self.n_restarts!r}, {self.max_iter!r}, {self.screen_iter!r}")
        return int(L)

    def fit(self, X, Y) -> SLFM:
        """Fit the hyperparameters to X (N, D) and Y (N, P); returns self.

        A 1-D Y is one output (P = 1; predictions are then (N, 1)).
        """
        with self._threads():
            return self._fit(X, Y)

    def _fit(self, X, Y) -> SLFM:
        X = _check_2d("X", X)
        Y = _check_2d("Y", Y, X.shape[0])
        N, D = X.shape
        P = Y.shape[1]
        if N < 2:
            raise ValueError(f"SLFM needs at least 2 rows; got X of shape {X.shape}")
        L = self._check_params(P)
        Xs, Ys = self._standardise(X, Y)
        sparse = self.sparse
        if sparse == "auto":
            sparse = N * P > EXACT_MAX_SIZE and N > self.n_inducing
        self.sparse_ = bool(sparse)
        rng = np.random.default_rng(self.random_state)
        init = initial_values(Xs, Ys, L, self.independent, float(self.noise_floor))
        Z0 = None
        if self.sparse_:
            idx = greedy_inducing(Xs, int(self.n_inducing), init.ell[0], rng)
            Z0 = np.broadcast_to(Xs[idx], (L, len(idx), D)).copy()
        layout = ParamLayout(P, L, D, self.independent,
                             Z0.shape[1] if (Z0 is not None and self.optimize_inducing) else 0,
                             float(self.noise_floor))
        starts = [layout.pack(init.W, init.ell, init.noise, Z0)]
        for _ in range(int(self.n_restarts)):
            W, ell, noise = random_start(init, rng, float(self.noise_floor))
            starts.append(layout.pack(W, ell, noise, Z0))
        best = self._optimise(self._objective(layout, Xs, Ys, Z0), starts, layout.bounds())
        W, ell, noise, Z = layout.unpack(best.x, Z0)
        self._W, self._ell, self._noise, self._Z = W, ell, noise, Z
        self._Xs, self._Ys = Xs, Ys
        self.optimizer_result_ = best
        self.n_features_in_, self.n_outputs_ = D, P
        self.W_ = W * self.y_scale_[:, None]
        self.lengthscales_ = ell * self.x_scale_
        self.noise_ = noise * self.y_scale_ ** 2
        self.log_marginal_likelihood_ = float(-best.fun - N * np.log(self.y_scale_).sum())
        if self.sparse_:
            self.inducing_inputs_ = Z * self.x_scale_ + self.x_mean_
        return self

    def _standardise(self, X: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """X and Y with zero mean and unit spread per column (a constant column keeps scale 1),
        the scales kept in ``x_mean_``, ``x_scale_``, ``y_mean_``, ``y_scale_``."""
        self.x_mean_, self.x_scale_ = X.mean(0), X.std(0)
        self.x_scale_[self.x_scale_ <= 1e-12 * (1.0 + np.abs(self.x_mean_))] = 1.0
        self.y_mean_, self.y_scale_ = Y.mean(0), Y.std(0)
        self.y_scale_[self.y_scale_ <= 1e-12 * (1.0 + np.abs(self.y_mean_))] = 1.0
        return (X - self.x_mean_) / self.x_scale_, (Y - self.y_mean_) / self.y_scale_

    def _objective(self, layout: ParamLayout, Xs: np.ndarray, Ys: np.ndarray,
                   Z0: np.ndarray | None) -> Callable[[np.ndarray], tuple[float, np.ndarray]]:
        """The negative log marginal likelihood (exact) or bound (sparse) and its gradient in
        the packed parameters; 1e300 where the covariance cannot be factored."""

        def objective(theta: np.ndarray) -> tuple[float, np.ndarray]:
            W, ell, noise, Z = layout.unpack(theta, Z0)
            try:
                if self.sparse_:
                    g = sparse_bound(Xs, Ys, W, ell, noise, Z, grad_Z=layout.M > 0)
                    dZ = g.dZ
                else:
                    g = exact_lml(Xs, Ys, W, ell, noise)
                    dZ = None
            except NumericalError:
                return 1e300, np.zeros_like(theta)
            if not np.isfinite(g.value):
                return 1e300, np.zeros_like(theta)
            return -g.value, -layout.pack_grad(g.dW, g.dlog_ell, g.dlog_noise, dZ)

        return objective

    def _optimise(self, objective: Callable, starts: list[np.ndarray], bounds: list):
        """L-BFGS-B from every start; the best result (SciPy's ``OptimizeResult``)."""
        best = None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RuntimeWarning)
            # with restarts, every start first runs ``screen_iter`` iterations; only the best one
            # continues to ``max_iter`` (most of a fit's evaluations are spent creeping along a
            # flat optimum, which the losing starts need not do)
            screen = int(self.screen_iter) if len(starts) > 1 else int(self.max_iter)
            screen = min(screen, int(self.max_iter))
            for x0 in starts:
                f0, _ = objective(x0)
                if f0 >= 1e299:
                    continue
                res = minimize(objective, x0, jac=True, method="L-BFGS-B", bounds=bounds,
                               options={"maxiter": screen})
                if best is None or res.fun < best.fun:
                    best = res
            if best is not None and screen < int(self.max_iter) and best.nit >= screen:
                nit = best.nit
                best = minimize(objective, best.x, jac=True, method="L-BFGS-B", bounds=bounds,
                                options={"maxiter": int(self.max_iter) - nit})
                best.nit += nit
        _pass_on(caught)
        if best is None or best.fun >= 1e299:
            raise NumericalError("SLFM fit failed: the likelihood could not be evaluated at any "
                                 "start (covariance not positive definite even with jitter); "
                                 "raise noise_floor or check the data for degenerate columns")
        return best

    # --------------------------------------------------------------- prediction
    def _check_fitted_X(self, X) -> np.ndarray:
        if not hasattr(self, "W_"):
            raise RuntimeError("this SLFM is not fitted yet; call fit(X, Y) first")
        X = _check_2d("X", X)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(f"X has {X.shape[1]} features but the SLFM was fitted with "
                             f"{self.n_features_in_}")
        return (X - self.x_mean_) / self.x_scale_

    def predict(self, X, return_cov: bool = False, include_noise: bool = True):
        """Predictive mean (N, P) and, with ``return_cov``, covariance across outputs (N, P, P).

        ``include_noise`` (default True) gives the distribution of observations y; False that of
        the noise-free f. Rows are predicted independently (marginal per row).
        """
        Xq = self._check_fitted_X(X)
        with self._threads():
            if self.sparse_:
                mean, cov = sparse_predict(self._Xs, self._Ys, self._W, self._ell, self._noise,
                                           self._Z, Xq)
            else:
                mean, cov = exact_predict(self._Xs, self._Ys, self._W, self._ell, self._noise,
                                          Xq)
        mean = self.y_mean_ + mean * self.y_scale_
        if not return_cov:
            return mean
        cov = cov * np.outer(self.y_scale_, self.y_scale_)
        if include_noise:
            idx = np.arange(self.n_outputs_)
            cov[:, idx, idx] += self.noise_
        return mean, cov

    def sample_y(self, X, n_samples: int = 1, random_state: int | None = 0,
                 include_noise: bool = True) -> np.ndarray:
        """Draws from each row's predictive distribution, shape (N, P, n_samples)."""
        mean, cov = self.predict(X, return_cov=True, include_noise=include_noise)
        rng = np.random.default_rng(random_state)
        w, V = np.linalg.eigh(cov)
        z = rng.standard_normal((mean.shape[0], mean.shape[1], int(n_samples)))
        z *= np.sqrt(np.maximum(w, 0.0))[:, :, None]
        return mean[:, :, None] + np.einsum("npk,nks->nps", V, z)

    # ------------------------------------------------------------------- export
    def to_arrays(self, dtype=np.float64) -> dict[str, np.ndarray]:
        """Flat arrays for ``varimo.runtime.predictor.SLFMPredictor.from_arrays`` (NumPy only).

        Keys: format, sparse, W, lengthscales, noise (standardised units), Z, R, B, mw, s_K, s_V
        (see ``runtime/predictor.py``), x_mean, x_scale, y_mean, y_scale. ``dtype=np.float32``
        halves the storage (see the runtime module for what that costs in precision).
        """
        if not hasattr(self, "W_"):
            raise RuntimeError("this SLFM is not fitted yet; call fit(X, Y) first")
        with self._threads():
            pa = self._predictor_arrays()
        out = {"W": self._W, "lengthscales": self._ell, "noise": self._noise, **pa,
               "x_mean": self.x_mean_, "x_scale": self.x_scale_, "y_mean": self.y_mean_,
               "y_scale": self.y_scale_}
        out = {k: np.asarray(v, dtype=dtype).copy() for k, v in out.items()}
        out["format"] = np.array(FORMAT)
        out["sparse"] = np.array(self.sparse_)
        return out

    def _predictor_arrays(self) -> dict[str, np.ndarray]:
        if self.sparse_:
            pa = sparse_arrays(self._Xs, self._Ys, self._W, self._ell, self._noise, self._Z)
        else:
            pa = exact_arrays(self._Xs, self._Ys, self._W, self._ell, self._noise)
        return pa

    def to_predictor(self) -> SLFMPredictor:
        """The NumPy-only runtime predictor of this model."""
        return SLFMPredictor.from_arrays(self.to_arrays())


class IndependentGP(SLFM):
    """One independent GP per output (W diagonal, L = P): ``SLFM(independent=True)``."""

    def __init__(self, *, sparse: bool | str = "auto", n_inducing: int = 100,
                 optimize_inducing: bool = False, noise_floor: float = 1e-6,
                 n_restarts: int = 2, max_iter: int = 500, screen_iter: int = 60,
                 random_state: int | None = 0, blas_threads: int | None = 1) -> None:
        super().__init__(None, independent=True, sparse=sparse, n_inducing=n_inducing,
                         optimize_inducing=optimize_inducing, noise_floor=noise_floor,
                         n_restarts=n_restarts, max_iter=max_iter, screen_iter=screen_iter,
                         random_state=random_state, blas_threads=blas_threads)
