"""Surrogates of the CCD data and their cross-validated comparison.

Three models fitted to the same points: the quadratic response surface (OLS), the PSO-BP
network, and a Gaussian process (scikit-learn, anisotropic RBF + white noise). Each is
scored by leave-one-out and k-fold cross-validation (RMSE and Q2 = 1 - PRESS/SS_tot);
``recommend`` applies the one-standard-error rule to both together.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import statsmodels.api as sm

from ..analysis.models import quadratic_matrix
from .bpnn import BPSettings, train_pso_bp

Fitter = Callable[[np.ndarray, np.ndarray], Callable[[np.ndarray], np.ndarray]]


def fit_quadratic(x: np.ndarray, y: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    names = [f"x{i}" for i in range(x.shape[1])]
    X = sm.add_constant(quadratic_matrix(x, names).to_numpy(), has_constant="add")
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    return lambda z: sm.add_constant(quadratic_matrix(z, names).to_numpy(), has_constant="add") @ beta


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
    kfold_predictions: np.ndarray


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
                   float(np.sqrt(press_kf / n)), 1 - press_kf / sst, loo, kf)


# simplest first: a quadratic's 10 coefficients, a GP's few hyperparameters, a network's weights
COMPLEXITY = ("rsm", "gp", "pso_bp")
RECOMMENDATION_RULE = (
    "one-standard-error rule over the leave-one-out and k-fold errors together: each model's "
    "loss is the mean over points of (LOO error^2 + k-fold error^2) / 2; among the models whose "
    "loss lies within one standard error (of that mean) of the smallest, the simplest "
    "(rsm < gp < pso_bp) is recommended")


def recommend(cv: dict[str, CVScore], y: np.ndarray) -> tuple[str, dict[str, dict[str, float]]]:
    """The recommended model by ``RECOMMENDATION_RULE``, and each model's loss and its SE.

    >>> y = np.zeros(4)
    >>> a = CVScore(0, 0, 0, 0, np.full(4, 1.0), np.full(4, 1.0))
    >>> b = CVScore(0, 0, 0, 0, np.array([0.9, 1.1, 0.9, 1.1]), np.full(4, 0.95))
    >>> recommend({"pso_bp": b, "rsm": a}, y)[0]   # b is not better by one SE: the simpler wins
    'rsm'
    """
    scores = {}
    for name, s in cv.items():
        loss = 0.5 * ((y - s.loo_predictions) ** 2 + (y - s.kfold_predictions) ** 2)
        se = float(loss.std(ddof=1) / np.sqrt(len(loss))) if len(loss) > 1 else 0.0
        scores[name] = {"loss": float(loss.mean()), "se": se}
    best = min(scores, key=lambda m: scores[m]["loss"])
    limit = scores[best]["loss"] + scores[best]["se"]
    order = sorted(scores, key=lambda m: (COMPLEXITY.index(m) if m in COMPLEXITY else len(COMPLEXITY), m))
    return next(m for m in order if scores[m]["loss"] <= limit), scores
