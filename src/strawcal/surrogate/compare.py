"""Surrogates of the CCD data and their cross-validated comparison.

Three models fitted to the same points: the quadratic response surface (OLS), the PSO-BP
network, and a Gaussian process (scikit-learn, anisotropic RBF + white noise). Each is
scored by leave-one-out and k-fold cross-validation (RMSE and Q2 = 1 - PRESS/SS_tot);
the recommended model is the one with the smallest LOO RMSE.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import statsmodels.api as sm
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from ..analysis.models import quadratic_matrix
from .bpnn import BPSettings, train_pso_bp

Fitter = Callable[[np.ndarray, np.ndarray], Callable[[np.ndarray], np.ndarray]]


def fit_quadratic(x: np.ndarray, y: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    names = [f"x{i}" for i in range(x.shape[1])]
    X = sm.add_constant(quadratic_matrix(x, names).to_numpy(), has_constant="add")
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    return lambda z: sm.add_constant(quadratic_matrix(z, names).to_numpy(), has_constant="add") @ beta


def fit_gp(x: np.ndarray, y: np.ndarray, seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    lo, hi = x.min(axis=0), x.max(axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    k = x.shape[1]
    kernel = ConstantKernel(1.0, (1e-3, 1e3)) * RBF(np.ones(k), (1e-2, 1e2)) + WhiteKernel(1e-2, (1e-6, 1e1))
    gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=3, random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        gp.fit((x - lo) / span, y)
    return lambda z: gp.predict((np.atleast_2d(z) - lo) / span)


def stratified_split(kinds: list[str], n_val: int, n_test: int, seed: int) -> dict[str, np.ndarray]:
    """Validation and test sets drawn round-robin over point types (centre, factorial, axial)."""
    rng = np.random.default_rng(seed)
    groups = {}
    for i, kind in enumerate(kinds):
        groups.setdefault(kind, []).append(i)
    pools = {k: list(rng.permutation(v)) for k, v in sorted(groups.items())}
    order = sorted(pools, key=lambda k: -len(pools[k]))

    def take(n):
        out = []
        while len(out) < n:
            progressed = False
            for k in order:
                if len(out) < n and len(pools[k]) > 1:  # keep each type in training
                    out.append(pools[k].pop())
                    progressed = True
            if not progressed:
                break
        return out

    val, test = take(n_val), take(n_test)
    train = sorted(i for v in pools.values() for i in v)
    return {"train": np.array(train, int), "validation": np.array(sorted(val), int),
            "test": np.array(sorted(test), int)}


def bp_fitter(names, settings: BPSettings, seed: int, x_range) -> Fitter:
    """Fit the whole PSO-BP pipeline on a subset (validation = 3 points of it, for LM)."""
    def fit(x, y):
        n = len(y)
        rng = np.random.default_rng(seed)
        idx = rng.permutation(n)
        n_val = min(3, max(1, n // 7))
        split = {"train": np.sort(idx[n_val:]), "validation": np.sort(idx[:n_val]),
                 "test": np.array([], int)}
        m = train_pso_bp(x, y, names, split, settings, seed, x_range)
        return m.predict
    return fit


@dataclass(frozen=True)
class CVScore:
    loo_rmse: float
    loo_q2: float
    kfold_rmse: float
    kfold_q2: float
    loo_predictions: np.ndarray


def cross_validate(fitter: Fitter, x: np.ndarray, y: np.ndarray, k: int = 5, seed: int = 0) -> CVScore:
    n = len(y)
    sst = float(((y - y.mean()) ** 2).sum())
    loo = np.empty(n)
    for i in range(n):
        mask = np.arange(n) != i
        loo[i] = fitter(x[mask], y[mask])(x[i:i + 1])[0]
    folds = np.array_split(np.random.default_rng(seed).permutation(n), k)
    kf = np.empty(n)
    for f in folds:
        mask = np.ones(n, bool)
        mask[f] = False
        kf[f] = fitter(x[mask], y[mask])(x[f])
    press_loo = float(((y - loo) ** 2).sum())
    press_kf = float(((y - kf) ** 2).sum())
    return CVScore(float(np.sqrt(press_loo / n)), 1 - press_loo / sst,
                   float(np.sqrt(press_kf / n)), 1 - press_kf / sst, loo)
