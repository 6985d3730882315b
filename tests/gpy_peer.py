"""GPy's LCM set up as exactly our SLFM (a dev-only peer, shared by tests/trainer/test_slfm_gpy.py
and benchmarks/bench_slfm.py): L = P rank-1 coregionalised RBF-ARD kernels with variance 1 and
kappa 0, per-output Gaussian noise, length scales started at sqrt(D) as ours are."""

from __future__ import annotations

import numpy as np


def gpy_lcm_model(X: np.ndarray, Y: np.ndarray, noise_floor: float | None = None):
    """A ``GPy.models.GPCoregionalizedRegression`` on rows X (N, D) and outputs Y (N, P); with
    ``noise_floor`` each output's noise variance is bounded to [noise_floor, 10]."""
    import GPy

    _, D = X.shape
    P = Y.shape[1]
    ks = [GPy.kern.RBF(D, ARD=True) for _ in range(P)]
    K = GPy.util.multioutput.LCM(input_dim=D, num_outputs=P, kernels_list=ks, W_rank=1)
    m = GPy.models.GPCoregionalizedRegression([X] * P, [Y[:, p:p + 1] for p in range(P)],
                                              kernel=K)
    for l in range(P):
        icm = getattr(m.sum, f"ICM{l}")
        icm.rbf.variance.fix(1.0)
        icm.B.kappa.fix(0.0)
        icm.rbf.lengthscale[:] = np.sqrt(D)
    if noise_floor is not None:
        for p in range(P):
            getattr(m.mixed_noise, f"Gaussian_noise_{p}").variance.constrain_bounded(
                noise_floor, 10.0, warning=False)
    m.update_model(False)  # GPy's Add kernel caches K(X): force a recompute
    m.update_model(True)
    return m
